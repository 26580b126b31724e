# No OPC UA security: nothing signed or encrypted. For a test bench only; both
# procrl.serve and procrl.plant_server warn when they run with it.
policy: none
mode: SignAndEncrypt
certificate: null
private_key: null
server_certificate: null
trusted: null
credentials_file: null
