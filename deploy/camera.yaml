# A depth camera publisher's secure config: `python -m twin.depth_stream publish ...
# --secure deploy/camera.yaml --connect tcp/ROBOT-PC:7447` (docs/deploy.md, section 6). It
# connects to the robot side, which authenticates it and routes its frames to the executor
# and the viewers; the cell's ACL lets the `camera` user put depth frames on
# bicell/camera/<name>/depth and answer bicell/camera/<name>/info, nothing else (no arm key).
# Made by `python -m link.secure credentials /etc/bicell --camera` and `... certs ... --camera`.
role: camera
prefix: bicell
credentials: ~/.config/bicell/camera.txt     # one line "camera:password", mode 0600
tls:
  root_ca_certificate: ~/.config/bicell/tls/ca.pem
  certificate: ~/.config/bicell/tls/camera.pem
  private_key: ~/.config/bicell/tls/camera.key     # mode 0600
  mutual: true
