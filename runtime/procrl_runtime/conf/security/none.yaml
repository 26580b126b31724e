# No OPC UA security: nothing signed or encrypted, so no certificates. For a test bench
# only; both procrl-serve and procrl-plant-server warn when they run with it.
policy: none
# User and password: PROCRL_OPCUA_USER and PROCRL_OPCUA_PASSWORD, or this file (user on
# line 1, password on line 2); never on the command line.
credentials_file: null
