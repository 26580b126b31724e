# procrl-certificate: procrl-certificate out=<stem> [role=client|server] [name=…] [days=365]
# Writes <stem>.der (the certificate) and <stem>.pem (its private key, mode 600).
defaults:
  - hydra_settings  # hydra writes nothing: the command writes only its two files
  - _self_

out: ???                       # the files' stem: <out>.der and <out>.pem
role: client                   # client: for procrl-serve; server: for procrl-plant-server
name: null                     # the application name; null: serve (client), plant_server (server)
days: 365                      # validity [days], a whole number >= 1
