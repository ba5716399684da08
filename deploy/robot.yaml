# The robot side's secure config: `python -m executor.bridges ur ... --secure deploy/robot.yaml`
# or `python -m twin serve TASK --secure deploy/robot.yaml` (docs/deploy.md).
# It listens on tls/HOST:PORT with mutual TLS, user/password authentication and the cell's
# ACL (link/secure.py): `executor` may command the arms, `viewer` may only subscribe and
# query, `camera` may only publish depth frames and answer camera info (deploy/camera.yaml),
# nothing else. Made by `python -m link.secure credentials /etc/bicell` and
# `python -m link.secure certs /etc/bicell/tls --robot-host <robot PC address>`.
role: robot
prefix: bicell
users: /etc/bicell/users.txt       # the executor line (viewer, camera optional), mode 0600
tls:                               # complete or absent; an empty block is refused
  certificate: /etc/bicell/tls/robot.pem
  private_key: /etc/bicell/tls/robot.key     # mode 0600
  root_ca_certificate: /etc/bicell/tls/ca.pem
  mutual: true                     # every peer shows a certificate of the cell's CA
