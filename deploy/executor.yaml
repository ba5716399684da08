# The executor's secure config: `python -m executor run plan.json --connect tcp/ROBOT-PC:7447
# --secure deploy/executor.yaml` (the endpoints become tls/...; docs/deploy.md).
role: executor
prefix: bicell
credentials: ~/.config/bicell/executor.txt   # one line "executor:password", mode 0600
tls:
  root_ca_certificate: ~/.config/bicell/tls/ca.pem
  certificate: ~/.config/bicell/tls/executor.pem
  private_key: ~/.config/bicell/tls/executor.key   # mode 0600
  mutual: true
