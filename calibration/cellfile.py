"""Write calibration results into the cell config: the file a person edits keeps its comments.

The YAML goes through ruamel.yaml's round trip (comments, key order, flow style and the
numbers' spelling kept): only the values that change are rewritten (the other arm's
base_pos/base_quat, a camera's pos/quat, or the top-level `servo:` section), each with a
comment naming the change. The new text is validated by twin.cell.load_cell before it
replaces the file; the previous file is kept beside it as `<name>.bak-<UTC stamp>`. The
rename is atomic: a reader sees the old config or the new one.
"""

from __future__ import annotations

import io
import os
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.error import YAMLError

from twin.cell import CellConfig, CellConfigError, load_cell
from twin.files import atomic_write


class CellWriteError(RuntimeError):
    """The cell config could not be updated (it is left as it was)."""


def _yaml() -> YAML:
    y = YAML()  # round trip
    y.width = 4096  # never fold a long line
    y.representer.add_representer(
        type(None), lambda r, _: r.represent_scalar("tag:yaml.org,2002:null", "null")
    )
    return y


def _load(text: str) -> CommentedMap:
    try:
        doc = _yaml().load(text)
    except YAMLError as e:
        msg = str(e).splitlines()[0]
        raise CellWriteError(f"the cell config is not valid YAML ({msg})") from None
    if not isinstance(doc, CommentedMap):
        raise CellWriteError("the cell config is not a YAML mapping")
    return doc


def _dump(doc: CommentedMap) -> str:
    buf = io.StringIO()
    _yaml().dump(doc, buf)
    return buf.getvalue()


def _flow(value):
    """A list or dict written on one line ([...] / {...})."""
    out = CommentedSeq(value) if isinstance(value, list) else CommentedMap(value)
    out.fa.set_flow_style()
    return out


def _numbers(v) -> list[float]:
    return [round(float(x), 9) + 0.0 for x in v]


def stamp(now: datetime | None = None) -> str:
    return (now or datetime.now(UTC)).strftime("%Y%m%dT%H%M%SZ")


def set_base_text(text: str, arm: str, pos, quat_wxyz, note: str) -> str:
    """The cell config text with arms.<arm>.base_pos / base_quat replaced."""
    doc = _load(text)
    block = doc.get("arms", {}).get(arm) if isinstance(doc.get("arms"), dict) else None
    if not isinstance(block, CommentedMap):
        raise CellWriteError(f"no 'arms: {arm}:' block")
    if not {"base_pos", "base_quat"} <= set(block):
        raise CellWriteError(f"'arms: {arm}:' has no base_pos/base_quat lines to replace")
    for key, v in (("base_pos", pos), ("base_quat", quat_wxyz)):
        block[key] = _flow(_numbers(v))
        block.yaml_add_eol_comment(f"# {note}", key)
    return _dump(doc)


def set_camera_text(text: str, name: str, pos, quat_wxyz, note: str) -> str:
    """The cell config text with cameras.<name>.pos / quat replaced (a look_at is replaced by
    the quat in its place). With no `cameras:` section (the default cameras), the section is
    written out with the defaults and this camera's new pose."""
    from twin.camera_section import DEFAULT_RAW

    doc = _load(text)
    cams = doc.get("cameras")
    if cams is None:
        cams = CommentedMap()
        for k, v in DEFAULT_RAW.items():
            cams[k] = CommentedMap((kk, _flow(list(vv))) for kk, vv in v.items())
        doc["cameras"] = cams
    if not isinstance(cams, CommentedMap) or not isinstance(cams.get(name), CommentedMap):
        raise CellWriteError(f"no 'cameras: {name}:' block")
    block = cams[name]
    block["pos"] = _flow(_numbers(pos))
    if "look_at" in block:
        block.insert(list(block).index("look_at"), "quat", _flow(_numbers(quat_wxyz)))
        del block["look_at"]
    else:
        block["quat"] = _flow(_numbers(quat_wxyz))
    for key in ("pos", "quat"):
        block.yaml_add_eol_comment(f"# {note}", key)
    return _dump(doc)


def set_section_text(text: str, key: str, value: dict, comment: str) -> str:
    """The text with the top-level section `key:` set to value (a mapping of one-line
    entries), replaced in place or appended."""
    doc = _load(text)
    section = CommentedMap()
    for k, v in value.items():
        section[k] = _flow(v) if isinstance(v, (dict, list)) else v
    doc[key] = section
    doc.yaml_add_eol_comment(f"# {comment}", key)
    return _dump(doc)


def replace_cell(path: Path, text: str, check, now: datetime | None = None) -> Path:
    """Validate `text` as a cell config (check(cell) may raise), back up `path`, replace it.

    Returns the backup path. Raises CellWriteError (and leaves path untouched) on failure.
    """
    path = Path(path)
    old = path.read_bytes()
    backup = path.with_name(f"{path.name}.bak-{stamp(now)}")
    k = 1
    while backup.exists():
        k += 1
        backup = path.with_name(f"{path.name}.bak-{stamp(now)}-{k}")
    _write_checked(path, text, check, before=lambda: atomic_write(backup, old))
    return backup


def _write_checked(path: Path, text: str, check, before=None) -> None:
    """Write `text` to a temporary name beside path, load it as a cell config and check(cell)
    it (CellWriteError when either fails, path untouched), call before() (the backup), then
    rename it onto path."""
    tmp = path.with_name(f".{path.name}.new{os.getpid()}")
    try:
        tmp.write_text(text)
        try:
            cell = load_cell(tmp)
        except CellConfigError as e:
            raise CellWriteError(f"the updated config would not load: {e}") from None
        check(cell)
        if before is not None:
            before()
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_base(
    path: Path, arm: str, T_world_base: np.ndarray, note: str, now: datetime | None = None
) -> Path:
    """Set arms.<arm>'s base pose in the cell config at path; returns the backup path."""
    from calibration.rigid import quat_wxyz

    pos, quat = T_world_base[:3, 3], quat_wxyz(T_world_base[:3, :3])
    text = set_base_text(Path(path).read_text(), arm, pos, quat, note)

    def check(cell: CellConfig) -> None:
        if not np.allclose(cell.T_world_base(arm), T_world_base, atol=1e-8):
            raise CellWriteError("the written base pose does not read back")

    return replace_cell(path, text, check, now)


def write_servo(path: Path, joints: dict, note: str, now: datetime | None = None) -> Path:
    """Set the `servo:` section (joint name -> twin.servo.JointResponse); returns the backup."""
    section = {name: dict(r.as_dict()) for name, r in joints.items()}
    text = set_section_text(Path(path).read_text(), "servo", section, note)

    def check(cell: CellConfig) -> None:
        for name, r in joints.items():
            got = cell.servo.get(name)
            if got is None or got.as_dict() != r.as_dict():
                raise CellWriteError(f"servo.{name} does not read back")

    return replace_cell(path, text, check, now)


def _write_new(path: Path, text: str, check) -> None:
    """Write a cell config at a path that does not exist yet: validated, then renamed."""
    path = Path(path)
    if not path.parent.is_dir():
        raise CellWriteError(f"{path.parent}: no such folder")
    _write_checked(path, text, check)


def write_camera(
    path: Path,
    name: str,
    T_world_cam: np.ndarray,
    note: str,
    out: Path | None = None,
    now: datetime | None = None,
) -> Path | None:
    """Set cameras.<name>'s optical frame (pos, quat) from the cell config at path, written to
    out (default: path itself). Returns the backup of the file replaced (None: out is new)."""
    from calibration.rigid import quat_wxyz

    pos, quat = T_world_cam[:3, 3], quat_wxyz(T_world_cam[:3, :3])
    text = set_camera_text(Path(path).read_text(), name, pos, quat, note)

    def check(cell: CellConfig) -> None:
        cam = next((c for c in cell.cameras if c.name == name), None)
        if cam is None or not np.allclose(cam.T_world_cam, T_world_cam, atol=1e-8):
            raise CellWriteError(f"the written pose of camera '{name}' does not read back")

    target = Path(path) if out is None else Path(out)
    if target.exists():
        return replace_cell(target, text, check, now)
    _write_new(target, text, check)
    return None
