"""Zenoh session configs for embedded runs (docs/protocol.md; docs/libraries.md 1 and 4).

Peer mode, explicit endpoints, multicast and gossip scouting off (sessions on one machine
otherwise find each other by multicast), and a short transport lease so that a frozen node
is noticed in about a second. The robot side listens; the executor connects.
"""

from __future__ import annotations

import json

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: where a depth camera publisher listens by default (twin.depth_stream): apart from the
#: robot side (7447) and a second bridge (7448, docs/deploy.md) on the same machine
DEFAULT_CAMERA_ENDPOINT = "tcp/127.0.0.1:7450"
DEFAULT_LEASE_MS = 1000  #: [ms] set on every node whose loss must be noticed


def make_config(
    listen: list[str] | tuple[str, ...] = (),
    connect: list[str] | tuple[str, ...] = (),
    lease_ms: int = DEFAULT_LEASE_MS,
    connect_timeout_ms: int | None = None,
    config_file: str | None = None,
) -> zenoh.Config:
    """A peer config with explicit endpoints and scouting off.

    connect_timeout_ms: when set, `zenoh.open` raises after that long if no connect endpoint
    answers (instead of retrying forever). config_file: a Zenoh JSON5 file (auth, ACL) to
    start from; the settings above are applied on top.
    """
    cfg = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    cfg.insert_json5("mode", json.dumps("peer"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("transport/link/tx/lease", str(int(lease_ms)))
    if connect_timeout_ms is not None and connect:
        cfg.insert_json5("connect/timeout_ms", str(int(connect_timeout_ms)))
        cfg.insert_json5("connect/exit_on_failure", "true")
    return cfg


def open_session(**kwargs) -> zenoh.Session:
    """`zenoh.open(make_config(**kwargs))`."""
    return zenoh.open(make_config(**kwargs))
