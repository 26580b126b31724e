# OPC UA Basic256Sha256, messages signed, not encrypted.
# Certificates: procrl-certificate out=<stem> role=client|server writes a pair.
policy: Basic256Sha256
mode: Sign
certificate: null          # this application's certificate (.der or .pem): required
private_key: null          # its private key (.pem): required
server_certificate: null   # serve: the server's certificate (.der/.pem), required; any: the one it presents
trusted: null              # plant_server: folder of client certificates it accepts (null: any valid)
# User and password: PROCRL_OPCUA_USER and PROCRL_OPCUA_PASSWORD, or this file (user on
# line 1, password on line 2); never on the command line.
credentials_file: null
