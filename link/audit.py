"""The robot side's audit trail (docs/deploy.md, "Audit log"): who was refused or dropped,
when and why, one line each.

Lines look like
`2026-12-21T23:18:51.374Z acl-denied peer=b638b655 (tcp/127.0.0.1:46988) why=...`: a UTC
time, a kind, the peer, the reason. Kinds:

- `auth-refused`: a connection whose user/password was refused (no credentials, unknown
  user, wrong password) or whose TLS handshake failed (no or a foreign certificate, plain
  TCP on a TLS port); peer: its address where Zenoh names it.
- `acl-denied`: a message or declaration of a connected peer that the cell's ACL denied
  (Zenoh does not name the key); peer: its Zenoh id and address.
- `connected` / `disconnected`: a peer's transport came up or went (with its certificate's
  common name under mutual TLS).
- `foreign` / `invalid`: a command the robot side's own rules dropped (another session's,
  an ended session's, a malformed one); peer: the session it claims.
- `hold`: the arm held, and why.

Zenoh refuses connections and applies the ACL inside its Rust core and says so only in its
own log: `ZenohLogTap` points that log (restricted to the few targets that report those
decisions, none of them per allowed message) at a pipe and turns its lines into audit
events. Every line goes to the audit file (mode 0600, appended); the console gets at most
`console_per_s` a second and then one line saying how many it left out. Time comes from the
injected `clock` (rate limit) and `wall` (the timestamps).
"""

from __future__ import annotations

import collections
import datetime
import os
import re
import sys
import threading
import time
from pathlib import Path

#: Zenoh's log, restricted to what the audit reads (eclipse-zenoh 1.10.2): accepted TCP
#: connections and refused authentications (per connection), TLS handshake failures, and
#: ACL interceptions ("Msg intercepted!", only for denied messages) inside the demux span
#: that names the peer (the span logs nothing of its own).
ZENOH_LOG_FILTER = ",".join(
    [
        "off",
        "zenoh_transport::unicast::establishment::accept=debug",
        "zenoh_link_tcp::unicast=debug",
        "zenoh_link_tls::unicast=debug",
        "zenoh::net::routing::interceptor=trace",
        "zenoh::net::routing::interceptor::access_control=off",
        "zenoh::net::primitives::demux=trace",
    ]
)
CONSOLE_PER_S = 5  #: audit lines a second on the console at most (all of them in the file)

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_ACCEPTED = re.compile(r"Accepted (TCP|TLS) connection on \S+: (\S+?)\.?(?: Common Name: (.*)\.)?$")
_THREAD = re.compile(r"^\S+\s+[A-Z]+\s+(\S+)\s+ThreadId")
_USRPWD = {
    "Invalid password": "wrong password",
    "Invalid user": "unknown user",
    "Expected extension": "no credentials",
}
_SRC = re.compile(r"src=[^ }]*?([0-9a-f]{6,32}):\d+")


def utc(t: float) -> str:
    """An ISO 8601 UTC time to the millisecond."""
    d = datetime.datetime.fromtimestamp(t, datetime.UTC)
    return d.strftime("%Y-%m-%dT%H:%M:%S.") + f"{d.microsecond // 1000:03d}Z"


def beside_console(name: str) -> Path | None:
    """A file beside stderr's when stderr is a file (`executor sim`'s twin.log in the run's
    folder, a bridge's log under a service manager), else None: where the robot side's
    audit log goes without --audit."""
    try:
        err = Path(os.readlink("/proc/self/fd/2"))
    except OSError:
        return None
    return err.with_name(name) if err.is_file() else None


class AuditLog:
    """Audit lines to a file (all) and the console (rate-limited). `record` may be called
    from any thread and never blocks on I/O: lines are queued and written by `drain`, which
    a writer thread calls every `every_s` once `start()`ed (tests call it themselves)."""

    def __init__(
        self,
        path: str | Path | None = None,
        console=None,
        console_per_s: int = CONSOLE_PER_S,
        name: str = "robot",
        clock=time.monotonic,
        wall=time.time,
        every_s: float = 0.05,
    ):
        self.path = Path(path) if path is not None else None
        self.console = sys.stderr if console is None else console
        self.console_per_s, self.name = console_per_s, name
        self.clock, self.wall, self.every_s = clock, wall, every_s
        self.counts: collections.Counter = collections.Counter()  #: lines per kind
        self._count_lock = threading.Lock()
        self._q: collections.deque[str] = collections.deque()
        self._window = None  # start of the console's current one-second window
        self._shown = 0  # console lines in it
        self._left_out = 0  # lines left out of the console in it
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._file = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
            os.chmod(self.path, 0o600)
            self._file = os.fdopen(fd, "a", buffering=1 << 16)

    def record(self, kind: str, peer: str, why: str) -> None:
        """One audit line (any thread)."""
        with self._count_lock:
            self.counts[kind] += 1
        self._q.append(f"{utc(self.wall())} {kind} peer={peer} why={why}")

    def drain(self) -> None:
        """Write the queued lines: all to the file, the console at most console_per_s per
        clock second, then one line saying how many it left out."""
        now = self.clock()
        if self._window is None or now - self._window >= 1.0:
            if self._left_out:
                where = f" (all in {self.path})" if self.path else ""
                self._say(f"{self._left_out} more audit lines in the last second{where}")
            self._window, self._shown, self._left_out = now, 0, 0
        while self._q:
            line = self._q.popleft()
            if self._file is not None:
                self._file.write(line + "\n")
            if self._shown < self.console_per_s:
                self._shown += 1
                self._say(line)
            else:
                self._left_out += 1
        if self._file is not None:
            self._file.flush()

    def _say(self, line: str) -> None:
        try:
            print(f"audit {self.name}: {line}", file=self.console, flush=True)
        except (OSError, ValueError):
            pass  # the console went away: the file still has it

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.drain()

    def start(self) -> AuditLog:
        self._thread = threading.Thread(target=self._run, name="audit", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self._window = None  # the last summary goes out now
        self.drain()
        if self._file is not None:
            self._file.close()
            self._file = None


class ZenohLogParser:
    """Zenoh log lines (ZENOH_LOG_FILTER) -> audit records (kind, peer, why)."""

    def __init__(self, audit: AuditLog):
        self.audit = audit
        self._last_accept: dict[str, str] = {}  # acceptor thread -> last peer address
        self.peers: dict[str, str] = {}  #: Zenoh id -> the peer's address (link events)
        self.names: dict[str, str] = {}  #: Zenoh id -> its certificate's common name

    def peer(self, zid_prefix: str) -> str:
        """A peer as `<first 8 hex of its Zenoh id> (address[, cert name])`. Zenoh's log may
        print an id without its leading zeros, so ids are compared without them."""
        short = zid_prefix.lstrip("0")
        for zid, addr in list(self.peers.items()):
            if zid.lstrip("0").startswith(short):
                cn = self.names.get(zid)
                return f"{zid[:8]} ({addr}{', cert ' + cn if cn else ''})"
        return zid_prefix

    def line(self, text: str) -> None:
        text = _ANSI.sub("", text).rstrip()
        m = _THREAD.match(text)
        thread = m.group(1) if m else ""
        if "Accepted " in text and " connection on " in text:
            a = _ACCEPTED.search(text)
            if a:
                self._last_accept[thread] = f"{a.group(1).lower()}/{a.group(2)}"
            return
        if "UsrPwd extension" in text:
            why = next((v for k, v in _USRPWD.items() if k in text), "user/password refused")
            self.audit.record("auth-refused", self._last_accept.get(thread, "?"), why)
            return
        if "zenoh_link_tls::unicast" in text and " WARN " in text:
            why = text.split("zenoh_link_tls::unicast: ", 1)[-1].split(". Hint:")[0]
            self.audit.record("auth-refused", "? (tls handshake)", f"tls: {why}")
            return
        if "Msg intercepted!" in text:
            s = _SRC.search(text)
            if s:  # inside a peer's demux span: that peer's message or declaration
                self.audit.record("acl-denied", self.peer(s.group(1)), "denied by the cell's ACL")
            # outside one: the robot side's own declarations withheld from a peer (egress)


class ZenohLogTap:
    """Zenoh's log (ZENOH_LOG_FILTER, or RUST_LOG where set) into a ZenohLogParser.

    zenoh-python writes its log to file descriptor 1: `start()` (before the session opens)
    points fd 1 at a pipe read by a thread, and gives Python's `sys.stdout` the original
    stdout back (a new descriptor), so the process's own output is unchanged. A process
    can do this once (Zenoh's log is set up once per process). With RUST_LOG set, Zenoh logs
    what it asks for and the tap copies every line to stderr."""

    def __init__(self, parser: ZenohLogParser):
        self.parser = parser
        self._thread: threading.Thread | None = None

    def start(self) -> ZenohLogTap:
        import zenoh

        sys.stdout.flush()
        r, w = os.pipe()
        saved = os.dup(1)
        os.dup2(w, 1)
        os.close(w)
        sys.stdout = os.fdopen(saved, "w", buffering=1)
        self._thread = threading.Thread(target=self._read, args=(r,), name="audit-zenoh")
        self._thread.daemon = True
        self._thread.start()
        zenoh.init_log_from_env_or(ZENOH_LOG_FILTER)
        return self

    def _read(self, fd: int) -> None:
        echo = bool(os.environ.get("RUST_LOG"))  # asked for Zenoh's log: it goes to stderr
        with os.fdopen(fd, "r", errors="replace") as f:
            for text in f:
                if echo:
                    sys.stderr.write(text)
                try:
                    self.parser.line(text)
                except Exception:  # noqa: BLE001 (a line the parser does not know: skip it)
                    pass


def watch_links(session, parser: ZenohLogParser):
    """`connected` / `disconnected` lines from the session's link events, and the peers'
    addresses (and certificate names) for the other lines. Returns the listener."""

    def on_link(ev) -> None:
        import zenoh

        link = ev.link
        zid = str(link.zid)
        cn = link.auth_identifier
        if ev.kind == zenoh.SampleKind.PUT:
            parser.peers[zid] = str(link.dst)
            if cn:
                parser.names[zid] = cn
            kind, why = "connected", f"authenticated on {link.src}"
        else:
            kind, why = "disconnected", f"link closed on {link.src}"
        name = f", cert {cn}" if cn else ""
        parser.audit.record(kind, f"{zid[:8]} ({link.dst}{name})", why)

    return session.info.declare_link_events_listener(on_link)


class RobotAudit:
    """The robot side's audit set-up: the log, the Zenoh log tap, the link events. Call
    `start()` before the session opens, `attach(session)` after, `close()` at the end;
    `arm_hook(arm)` is the `audit` callback of an ArmCore."""

    def __init__(self, path=None, console=None, name="robot", tap=True, **kw):
        self.log = AuditLog(path, console, name=name, **kw)
        self.parser = ZenohLogParser(self.log)
        self.tap = ZenohLogTap(self.parser) if tap else None
        self._links = None

    def start(self) -> RobotAudit:
        if self.tap is not None:
            self.tap.start()
        self.log.start()
        return self

    def attach(self, session) -> None:
        self._links = watch_links(session, self.parser)

    def arm_hook(self, arm: str):
        def hook(kind: str, peer: str, why: str) -> None:
            self.log.record(kind, peer, f"{arm}: {why}")

        return hook

    def close(self) -> None:
        if self._links is not None:
            try:
                self._links.undeclare()
            except Exception:  # noqa: BLE001 (the session may be closed already)
                pass
        self.log.close()
