# The robot side's secure config: `python -m executor.bridges ur ... --secure deploy/robot.yaml`
# or `python -m twin serve TASK --secure deploy/robot.yaml` (docs/deploy.md).
# It listens with user/password authentication and the cell's ACL (link/secure.py):
# `executor` may command the arms, `viewer` may only subscribe and query, nothing else.
role: robot
prefix: bicell
users: /etc/bicell/users.txt       # "user:password" lines, owned by the bridge's user, mode 0600
# tls:                             # optional: endpoints become tls/HOST:PORT
#   certificate: /etc/bicell/tls/robot.pem
#   private_key: /etc/bicell/tls/robot.key
#   root_ca_certificate: /etc/bicell/tls/ca.pem
