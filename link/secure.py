"""Secure cell network: TLS, user/password authentication and the cell's access control list.

A secure config is a small YAML file (docs/deploy.md; examples in deploy/) with a `role`:

- `robot` (the twin server or a bridge; it listens): `users`, the Zenoh dictionary file of
  `user:password` lines, exactly the users the cell's ACL names (`executor`, optionally
  `viewer` and `camera`). The robot side applies the cell's ACL (`cell_acl`): the `executor`
  user may publish servo, gripper and hold commands and declare the executor's token; the
  `viewer` user may only subscribe and query; the `camera` user may only publish depth
  frames on `<prefix>/camera/<name>/depth` and answer `<prefix>/camera/<name>/info`
  (the executor and viewers subscribe and query them); everything else is denied.
- `executor` / `viewer` / `camera` (they connect): `credentials`, a file with one
  `user:password` line whose user is the role's own. A camera (twin.depth_stream publish)
  connects in Zenoh client mode, so that the robot side routes its frames to the executor
  and viewers connected to it (a peer does not route between other peers).

`tls` (optional, but complete when present): the robot needs `certificate` and
`private_key` (and `root_ca_certificate` with `mutual: true`, to verify the peers'
certificates); a connecting role needs `root_ca_certificate` (and its own `certificate` and
`private_key` with `mutual: true`). `python -m link.secure certs DIR` makes a CA and all of
these. Credentials and private keys must not be readable by group or others (mode 0600):
anything else, an empty `tls` block, a missing file or field, is a `SecureConfigError` with
one line naming the file and field. Relative paths are relative to the config file.

`open_secure_session` opens the Zenoh session and fails fast with one line when the other
side refuses the credentials (Zenoh otherwise retries silently).
"""

from __future__ import annotations

import json
import os
import secrets
import stat
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml
import zenoh

from link.zenoh_cfg import DEFAULT_LEASE_MS, make_config

ROLES = ("robot", "executor", "viewer", "camera")
#: our tls fields -> Zenoh's transport/link/tls keys (eclipse-zenoh 1.10.2), per side
ZENOH_TLS_KEYS = {
    "listen": {
        "root_ca_certificate": "root_ca_certificate",
        "certificate": "listen_certificate",
        "private_key": "listen_private_key",
    },
    "connect": {
        "root_ca_certificate": "root_ca_certificate",
        "certificate": "connect_certificate",
        "private_key": "connect_private_key",
    },
}
TLS_FILES = ("root_ca_certificate", "certificate", "private_key")
EXECUTOR_USER, VIEWER_USER, CAMERA_USER = "executor", "viewer", "camera"
ACL_USERS = (EXECUTOR_USER, VIEWER_USER, CAMERA_USER)  #: the users the cell's ACL names
DEFAULT_PREFIX = "bicell"


class SecureConfigError(ValueError):
    """A secure config that cannot be used; str() is one line (file, field, what to do)."""


class AuthError(zenoh.ZError):
    """The other side did not accept this session (credentials) or did not answer; a
    zenoh.ZError, so callers that handle Zenoh's own connection errors handle it too."""


@dataclass(frozen=True)
class SecureConfig:
    role: str  #: robot, executor, viewer or camera
    path: Path  #: the config file
    prefix: str = DEFAULT_PREFIX
    users: Path | None = None  #: robot: the user:password dictionary
    user: str = ""  #: executor/viewer/camera: from the credentials file
    password: str = field(default="", repr=False)
    credentials: Path | None = None
    tls: dict = field(default_factory=dict)  #: root_ca_certificate, certificate, private_key
    mutual: bool = False  #: mutual TLS: both sides present a certificate of the cell's CA
    usernames: tuple[str, ...] = ()  #: robot: the users in its dictionary

    @property
    def transport(self) -> str:
        return "tls" if self.tls else "tcp"

    def describe(self) -> str:
        """What this config puts in force, one line (the start lines, `check`)."""
        if self.tls:
            tls = "tls (mutual, certificates of the cell's CA)" if self.mutual else "tls"
        else:
            tls = "tcp (no tls: traffic in clear)"
        if self.role == "robot":
            auth = f"user/password ({', '.join(self.usernames)})"
            acl = f"acl {self.prefix}/** default deny (executor commands, viewer watches"
            acl += ", camera publishes depth)" if CAMERA_USER in self.usernames else ")"
            return f"{tls}, {auth}, {acl}"
        return f"{tls}, user/password as '{self.user}'"

    def endpoint(self, e: str) -> str:
        """The endpoint as this config runs it (tcp/ <-> tls/)."""
        return _with_proto(e, self.transport + "/")

    def zenoh_config(
        self,
        listen=(),
        connect=(),
        lease_ms: int = DEFAULT_LEASE_MS,
        connect_timeout_ms: int | None = None,
    ):
        """The Zenoh config: make_config's defaults plus authentication, ACL and TLS. Only
        the robot side listens (a connecting role's listener would take unauthenticated
        peers): listen endpoints with another role are a SecureConfigError."""
        if listen and self.role != "robot":
            raise SecureConfigError(
                f"{self.path}: a {self.role} config connects to the robot side; only a robot "
                "config listens (give --connect, not --listen)"
            )
        listen = [self.endpoint(e) for e in listen]
        connect = [self.endpoint(e) for e in connect]
        cfg = make_config(listen, connect, lease_ms, connect_timeout_ms)
        if self.role == "camera":  # the robot side routes a client's frames to its peers
            cfg.insert_json5("mode", json.dumps("client"))
        if self.role == "robot":
            cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(self.users)))
            cfg.insert_json5("access_control", json.dumps(cell_acl(self.prefix, self.mutual)))
        else:
            cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(self.user))
            cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(self.password))
        if self.tls:
            keys = ZENOH_TLS_KEYS["listen" if self.role == "robot" else "connect"]
            tls = {keys[k]: str(v) for k, v in self.tls.items()}
            tls["enable_mtls"] = self.mutual
            cfg.insert_json5("transport/link/tls", json.dumps(tls))
        return cfg


def _with_proto(endpoint: str, proto: str) -> str:
    """tcp/HOST:PORT <-> tls/HOST:PORT as the config asks."""
    for p in ("tcp/", "tls/"):
        if endpoint.startswith(p):
            return proto + endpoint[len(p) :]
    return endpoint


def cell_acl(prefix: str = DEFAULT_PREFIX, mutual: bool = False) -> dict:
    """The robot side's access control list (checked with eclipse-zenoh 1.10.2).

    ingress: messages from a peer into the robot side; egress: what the robot side sends to
    it (its states, replies, its token and its own declarations: without egress
    `declare_subscriber` an executor would never route its setpoints here). mutual: a
    subject needs the user's certificate (common name = the user) as well as its password.

    The camera (a client of the robot side, which routes for it) may put depth frames and
    declare and answer its info queryable, nothing else; the robot side forwards it the
    executor's and viewers' subscriptions to depth frames and their info queries (they
    subscribe and query under watch_in, and get the frames and replies under watch_out)."""
    p = prefix
    watch = [f"{p}/**"]
    commands = [f"{p}/*/servo", f"{p}/*/gripper", f"{p}/*/hold"]
    depth, info = f"{p}/camera/*/depth", f"{p}/camera/*/info"
    rules = [
        {  # the executor commands the arms and declares its liveliness token
            "id": "executor_commands",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["put"],
            "key_exprs": commands,
        },
        {
            "id": "executor_token",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["liveliness_token"],
            "key_exprs": [f"{p}/executor/alive"],
        },
        {  # the robot side's own declarations reach the executor (routing of commands)
            "id": "robot_routes",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["declare_subscriber", "declare_liveliness_subscriber"],
            "key_exprs": [*commands, f"{p}/executor/alive"],
        },
        {  # both users watch: subscribe and query in, states, replies and tokens out
            "id": "watch_in",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": [
                "declare_subscriber",
                "declare_liveliness_subscriber",
                "query",
                "liveliness_query",
            ],
            "key_exprs": watch,
        },
        {
            "id": "watch_out",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["put", "reply", "liveliness_token", "declare_queryable"],
            "key_exprs": watch,
        },
        {  # a camera publishes its frames and answers its info, on camera keys only
            "id": "camera_frames",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["put"],
            "key_exprs": [depth],
        },
        {
            "id": "camera_info",
            "permission": "allow",
            "flows": ["ingress"],
            "messages": ["declare_queryable", "reply"],
            "key_exprs": [info],
        },
        {  # the watchers' subscriptions and info queries reach the camera
            "id": "camera_routes",
            "permission": "allow",
            "flows": ["egress"],
            "messages": ["declare_subscriber", "query"],
            "key_exprs": [depth, info],
        },
    ]
    cam_rules = ("camera_frames", "camera_info", "camera_routes")
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": [
            {"id": "executors", "usernames": [EXECUTOR_USER]}
            | ({"cert_common_names": [EXECUTOR_USER]} if mutual else {}),
            {"id": "viewers", "usernames": [VIEWER_USER]}
            | ({"cert_common_names": [VIEWER_USER]} if mutual else {}),
            {"id": "cameras", "usernames": [CAMERA_USER]}
            | ({"cert_common_names": [CAMERA_USER]} if mutual else {}),
        ],
        "policies": [
            {
                "id": "executor_policy",
                "rules": [r["id"] for r in rules if r["id"] not in cam_rules],
                "subjects": ["executors"],
            },
            {
                "id": "viewer_policy",
                "rules": ["watch_in", "watch_out"],
                "subjects": ["viewers"],
            },
            {
                "id": "camera_policy",
                "rules": list(cam_rules),
                "subjects": ["cameras"],
            },
        ],
    }


# --- loading ---------------------------------------------------------------------------------
def _resolve(cfg_path: Path, value) -> Path:
    p = Path(os.path.expanduser(value))
    return p if p.is_absolute() else (cfg_path.parent / p)


def _private_file(cfg_path: Path, key: str, value, what: str = "the credentials") -> Path:
    if not isinstance(value, str) or not value:
        raise SecureConfigError(f"{cfg_path}: '{key}' must name a file")
    p = _resolve(cfg_path, value)
    if not p.is_file():
        raise SecureConfigError(f"{cfg_path}: {key} file {p} does not exist (docs/deploy.md)")
    mode = stat.S_IMODE(p.stat().st_mode)
    if mode & 0o077:
        raise SecureConfigError(
            f"{p}: mode {mode:04o} lets group or others read {what}: chmod 600 {p}"
        )
    return p.resolve()


def _lines(p: Path) -> list[str]:
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise SecureConfigError(f"{p}: cannot read ({e})") from None
    return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]


def _user_password(p: Path) -> tuple[str, str]:
    lines = _lines(p)
    if len(lines) != 1 or ":" not in lines[0]:
        raise SecureConfigError(f"{p}: expected one line 'user:password'")
    user, password = lines[0].split(":", 1)
    if not user or not password:
        raise SecureConfigError(f"{p}: empty user or password")
    return user, password


def read_users(p: Path) -> dict[str, str]:
    """The robot's dictionary: exactly the users the cell's ACL names, executor among them
    (a user the ACL does not name would still get a session: refused here)."""
    users: dict[str, str] = {}
    for n, ln in enumerate(_lines(p), 1):
        user, sep, password = ln.partition(":")
        if not sep or not user or not password:
            raise SecureConfigError(f"{p}: entry {n} is not 'user:password'")
        if user not in ACL_USERS:
            raise SecureConfigError(
                f"{p}: user {user!r} is not one the cell's ACL names "
                f"({', '.join(ACL_USERS)}): remove its line"
            )
        if user in users:
            raise SecureConfigError(f"{p}: user {user!r} is listed twice")
        users[user] = password
    if EXECUTOR_USER not in users:
        raise SecureConfigError(f"{p}: no '{EXECUTOR_USER}:password' line")
    return users


def _tls(path: Path, d: dict, role: str) -> tuple[dict, bool]:
    """The tls block: absent, or complete for the role (an empty block is an error)."""
    if "tls" not in d:
        return {}, False
    tls = d["tls"]
    if tls is None or tls == {}:
        raise SecureConfigError(
            f"{path}: 'tls' is empty: give its files (python -m link.secure certs) or remove it"
        )
    if not isinstance(tls, dict):
        raise SecureConfigError(f"{path}: 'tls' must be a mapping")
    known = (*TLS_FILES, "mutual")
    for k in tls:
        if k not in known:
            raise SecureConfigError(f"{path}: unknown tls field {k!r} (fields: {sorted(known)})")
    mutual = tls.get("mutual", False)
    if not isinstance(mutual, bool):
        raise SecureConfigError(f"{path}: tls mutual must be true or false, not {mutual!r}")
    m = " with mutual: true"
    if role == "robot":
        need = [("certificate", ""), ("private_key", "")] + mutual * [("root_ca_certificate", m)]
    else:
        need = [("root_ca_certificate", "")] + mutual * [("certificate", m), ("private_key", m)]
    for k, why in need:
        if tls.get(k) in (None, ""):
            raise SecureConfigError(f"{path}: tls needs {k} on the {role} side{why}")
    if ("certificate" in tls) != ("private_key" in tls):
        raise SecureConfigError(f"{path}: tls certificate and private_key go together")
    out = {}
    for k in TLS_FILES:
        if k not in tls:
            continue
        v = tls[k]
        if not isinstance(v, str) or not v:
            raise SecureConfigError(f"{path}: tls {k} must name a file")
        if k == "private_key":
            out[k] = _private_file(path, f"tls {k}", v, "the private key")
            continue
        f = _resolve(path, v)
        if not f.is_file():
            raise SecureConfigError(f"{path}: tls {k} file {f} does not exist")
        out[k] = f.resolve()
    return out, mutual


def load_secure(path: str | Path, role: str | tuple[str, ...] | None = None) -> SecureConfig:
    """Read and check a secure config; `role` (if given: one, or a tuple of those accepted)
    is what the caller needs."""
    path = Path(path)
    try:
        d = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise SecureConfigError(f"{path}: no such secure config") from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise SecureConfigError(f"{path}: not a readable YAML file ({first})") from None
    if not isinstance(d, dict):
        raise SecureConfigError(f"{path}: expected a mapping with 'role'")
    known = {"role", "prefix", "users", "credentials", "tls"}
    extra = sorted(set(d) - known)
    if extra:
        raise SecureConfigError(f"{path}: unknown field {extra[0]!r} (fields: {sorted(known)})")
    r = d.get("role")
    if r not in ROLES:
        raise SecureConfigError(f"{path}: role {r!r}, expected one of {', '.join(ROLES)}")
    wanted = (role,) if isinstance(role, str) else role
    if wanted is not None and r not in wanted:
        need = " or ".join(wanted)
        raise SecureConfigError(f"{path}: role {r}, but this command needs a {need} config")
    prefix = d.get("prefix", DEFAULT_PREFIX)
    if not isinstance(prefix, str) or not prefix or any(c in prefix for c in "*?#$ "):
        raise SecureConfigError(f"{path}: prefix {prefix!r} is not a plain key prefix")
    tls, mutual = _tls(path, d, r)
    if r == "robot":
        users = _private_file(path, "users", d.get("users"))
        names = tuple(read_users(users))
        return SecureConfig(r, path, prefix, users=users, tls=tls, mutual=mutual, usernames=names)
    cred = _private_file(path, "credentials", d.get("credentials"))
    user, password = _user_password(cred)
    if user != r:
        raise SecureConfigError(
            f"{cred}: user {user!r}, but a {r} config authenticates as {r!r} "
            f"(the cell's ACL names {', '.join(ACL_USERS)})"
        )
    return SecureConfig(
        r, path, prefix, user=user, password=password, credentials=cred, tls=tls, mutual=mutual
    )


def check_cell(configs: list[SecureConfig]) -> list[str]:
    """Cross-checks of a robot config against the executor/viewer configs given with it:
    each one's user is in the robot's users file with the same password, the prefix and
    the transport (tls, mutual) agree. Returns one line per problem (none: consistent)."""
    robots = [c for c in configs if c.role == "robot"]
    if not robots:
        return []
    robot = robots[0]
    users = read_users(robot.users)
    out = []
    for c in configs:
        if c.role == "robot":
            continue
        if c.user not in users:
            out.append(f"{c.path}: user {c.user!r} is not in {robot.users}")
        elif users[c.user] != c.password:
            out.append(f"{c.path}: the password of {c.user!r} differs from {robot.users}")
        if c.prefix != robot.prefix:
            out.append(f"{c.path}: prefix {c.prefix}, but {robot.path} says {robot.prefix}")
        if bool(c.tls) != bool(robot.tls) or c.mutual != robot.mutual:
            out.append(f"{c.path}: {c.describe().split(',')[0]}, but {robot.path} runs "
                       f"{robot.describe().split(',')[0]}")  # fmt: skip
    return out


def open_secure_session(
    sc: SecureConfig,
    listen=(),
    connect=(),
    lease_ms: int = DEFAULT_LEASE_MS,
    connect_timeout_ms: int = 3000,
):
    """zenoh.open with the secure config; a connector that is refused (wrong credentials,
    unknown user) or not answered raises AuthError (one line) after connect_timeout_ms."""
    cfg = sc.zenoh_config(listen, connect, lease_ms, connect_timeout_ms if connect else None)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as e:
        first = str(e).strip().splitlines()[0].split(" at ")[0] if str(e).strip() else "refused"
        if connect:
            eps = ", ".join(connect)
            raise AuthError(
                f"cannot open an authenticated session to {eps} as '{sc.user}' "
                f"({sc.credentials}): refused or unreachable within {connect_timeout_ms} ms "
                f"(wrong password, unknown user, or nothing listening) [{first}]"
            ) from None
        raise AuthError(f"cannot listen on {', '.join(listen)}: {first}") from None


# --- credentials -----------------------------------------------------------------------------
def _write_private(path: Path, text: str) -> None:
    """Write a 0600 file atomically (temp file + rename)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def make_credentials(folder: str | Path, users=(EXECUTOR_USER, VIEWER_USER)) -> dict[str, Path]:
    """Random passwords: `users.txt` (the robot side's dictionary) and `<user>.txt` (one per
    connecting user), all mode 0600, in folder (created 0700). users: the cell's ACL users
    (executor among them; add CAMERA_USER for a cell with depth cameras). Returns name ->
    path."""
    bad = [u for u in users if u not in ACL_USERS]
    if bad or EXECUTOR_USER not in users or len(set(users)) != len(users):
        raise SecureConfigError(
            f"users {', '.join(users)}: each once, the executor among them, only "
            f"{', '.join(ACL_USERS)}"
        )
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    pw = {u: secrets.token_urlsafe(24) for u in users}
    out = {"users": folder / "users.txt"}
    _write_private(out["users"], "".join(f"{u}:{p}\n" for u, p in pw.items()))
    for u, p in pw.items():
        out[u] = folder / f"{u}.txt"
        _write_private(out[u], f"{u}:{p}\n")
    return out


#: the files `certs` writes, all mode 0600: the CA, and a certificate and key per side (and
#: for the cameras with `--camera`: CAMERA_CERT_FILES)
CERT_FILES = ("ca.pem", "ca.key", "robot.pem", "robot.key", "executor.pem", "executor.key",
              "viewer.pem", "viewer.key")  # fmt: skip
CAMERA_CERT_FILES = ("camera.pem", "camera.key")
DEFAULT_HOSTS = ("127.0.0.1", "localhost")


def _san(hosts):
    import ipaddress

    from cryptography import x509

    names = []
    for h in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            if not h or any(c in h for c in " /:*"):
                raise SecureConfigError(f"host {h!r} is neither an IP address nor a name") from None
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def make_certs(
    folder: str | Path,
    robot_hosts=DEFAULT_HOSTS,
    executor_hosts=DEFAULT_HOSTS,
    viewer_hosts=DEFAULT_HOSTS,
    days: int = 3650,
    now=None,
    camera_hosts=None,
) -> dict[str, Path]:
    """A CA for the cell and, signed by it, a certificate and key for the robot side (TLS
    server; subjectAltName: robot_hosts, the addresses and names the executor connects to),
    the executor and the viewers (TLS clients for mutual TLS; CN = the user), and with
    camera_hosts (not None) the cameras' (CN camera; one certificate for the cell's camera
    publishers, as one password). ECDSA P-256,
    PEM, every file mode 0600 in folder (created 0700), each written to a temp name and
    renamed. now: the certificates' start (default: the current time). Returns name -> path."""
    import datetime

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if days < 1:
        raise SecureConfigError(f"--days {days}: a certificate must be valid for a day at least")
    sans = {"robot": _san(robot_hosts), "executor": _san(executor_hosts),
            "viewer": _san(viewer_hosts)}  # fmt: skip
    if camera_hosts is not None:
        sans[CAMERA_USER] = _san(camera_hosts)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    now = now or datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)

    def name(cn):
        return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "bicell"),
                          x509.NameAttribute(NameOID.COMMON_NAME, cn)])  # fmt: skip

    def key_pem(k):
        return k.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        ).decode()

    def cert_pem(c):
        return c.public_bytes(serialization.Encoding.PEM).decode()

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = name("bicell cell CA")
    ku = dict(content_commitment=False, data_encipherment=False, encipher_only=False,
              decipher_only=False)  # fmt: skip
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                **ku,
            ),  # fmt: skip
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), False)
        .sign(ca_key, hashes.SHA256())
    )
    out = {"ca.pem": folder / "ca.pem", "ca.key": folder / "ca.key"}
    _write_private(out["ca.key"], key_pem(ca_key))
    _write_private(out["ca.pem"], cert_pem(ca))
    for who in sans:
        k = ec.generate_private_key(ec.SECP256R1())
        usage = (
            ExtendedKeyUsageOID.SERVER_AUTH if who == "robot" else ExtendedKeyUsageOID.CLIENT_AUTH
        )
        c = (
            x509.CertificateBuilder()
            .subject_name(name(who))
            .issuer_name(ca_name)
            .public_key(k.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(start)
            .not_valid_after(end)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    key_encipherment=False,
                    key_agreement=False,
                    key_cert_sign=False,
                    crl_sign=False,
                    **ku,
                ),  # fmt: skip
                critical=True,
            )
            .add_extension(x509.ExtendedKeyUsage([usage]), critical=False)
            .add_extension(sans[who], critical=False)
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
            )
            .sign(ca_key, hashes.SHA256())
        )
        out[f"{who}.key"] = folder / f"{who}.key"
        out[f"{who}.pem"] = folder / f"{who}.pem"
        _write_private(out[f"{who}.key"], key_pem(k))
        _write_private(out[f"{who}.pem"], cert_pem(c))
    return out


def is_secure_config(path) -> bool:
    """A secure config (YAML) rather than a raw Zenoh JSON5 file."""
    return Path(path).suffix.lower() in (".yaml", ".yml")


def main(argv=None) -> int:
    """python -m link.secure credentials FOLDER | certs FOLDER | check CONFIG..."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m link.secure", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("credentials", help="create users.txt, executor.txt, viewer.txt (0600)")
    c.add_argument("folder")
    c.add_argument("--camera", action="store_true",
                   help="also the depth cameras' user: a camera line and camera.txt")  # fmt: skip
    c.add_argument("--force", action="store_true", help="replace existing files")
    t = sub.add_parser("certs", help="create a CA and TLS certificates and keys (0600)")
    t.add_argument("folder")
    hosts = ", ".join(DEFAULT_HOSTS)
    for who in ("robot", "executor", "viewer", "camera"):
        t.add_argument(f"--{who}-host", action="append", default=None, metavar="HOST",
                       help=f"an IP address or name of the {who}'s machine for its "
                       f"subjectAltName (repeatable; default {hosts})")  # fmt: skip
    t.add_argument("--camera", action="store_true",
                   help="also the depth cameras' certificate and key (camera.pem, camera.key; "
                   "implied by --camera-host)")  # fmt: skip
    t.add_argument("--days", type=int, default=3650, help="validity (default 3650)")
    t.add_argument("--force", action="store_true", help="replace existing files")
    k = sub.add_parser("check", help="load secure configs, say what each puts in force, and "
                       "cross-check a robot config against the others given")  # fmt: skip
    k.add_argument("config", nargs="+")
    args = ap.parse_args(argv)
    if args.cmd in ("credentials", "certs"):
        f = Path(args.folder)
        first = f / ("users.txt" if args.cmd == "credentials" else "ca.pem")
        if first.exists() and not args.force:
            print(f"error: {first} exists (--force replaces it)", file=sys.stderr)
            return 2
        try:
            if args.cmd == "credentials":
                users = (EXECUTOR_USER, VIEWER_USER) + (CAMERA_USER,) * args.camera
                made = make_credentials(f, users)
            else:
                camera = args.camera_host or (DEFAULT_HOSTS if args.camera else None)
                made = make_certs(
                    f,
                    args.robot_host or DEFAULT_HOSTS,
                    args.executor_host or DEFAULT_HOSTS,
                    args.viewer_host or DEFAULT_HOSTS,
                    args.days,
                    camera_hosts=camera,
                )
        except (SecureConfigError, OSError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        for name, p in made.items():
            print(f"{name}: {p}")
        return 0
    try:
        configs = [load_secure(c) for c in args.config]
        problems = check_cell(configs)
    except SecureConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if problems:
        print(f"error: {problems[0]}", file=sys.stderr)
        return 2
    for sc in configs:
        who = f"users {sc.users}" if sc.role == "robot" else f"credentials {sc.credentials}"
        print(f"{sc.path}: {sc.role}, prefix {sc.prefix}, {sc.describe()}; {who}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
