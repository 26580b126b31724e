# procrl.plant_server: python -m procrl.plant_server [plant overrides] endpoint=… period=…
# A procrl plant config served over OPC UA, its process env stepped (procrl.deploy.plant_server):
# the settings are the runtime's plant server's (plant_server_settings.yaml: endpoint,
# period, noise, disturbances, faults, set-point changes, security), the plant procrl's.
defaults:
  - plant: paper
  - plant_server_settings
  - _self_
