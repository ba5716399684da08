# A viewer's secure config: may subscribe to states and query info, never command (docs/deploy.md).
role: viewer
prefix: bicell
credentials: ~/.config/bicell/viewer.txt     # one line "viewer:password", mode 0600
tls:
  root_ca_certificate: ~/.config/bicell/tls/ca.pem
  certificate: ~/.config/bicell/tls/viewer.pem
  private_key: ~/.config/bicell/tls/viewer.key     # mode 0600
  mutual: true
