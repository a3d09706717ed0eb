"""Reading and writing oriented clouds as PLY (docs/method.md: per-vertex x y z nx ny nz).

A small, strict reader of our own rather than Open3D's: Open3D returns an empty cloud for
a file that is not PLY and silently drops missing normals, while the planner's contract
is an error that names the problem (exit 2). ASCII, binary little- and big-endian files
are read; elements other than ``vertex`` (faces, …) are skipped where they come after it,
and may precede it only when their rows have a fixed size.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from grasp.cloud import CloudError, OrientedCloud

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_REQUIRED = ("x", "y", "z", "nx", "ny", "nz")
_MAX_HEADER = 64 * 1024


class _Element:
    def __init__(self, name: str, count: int) -> None:
        self.name = name
        self.count = count
        self.props: list[tuple[str, str]] = []  # (name, numpy code); list props rejected
        self.has_list = False


def _parse_header(raw: bytes, path: str) -> tuple[str, list[_Element], int]:
    if not raw.startswith(b"ply"):
        raise CloudError(f"{path}: not a PLY file (no 'ply' magic)")
    end = raw.find(b"end_header")
    if end < 0 or end > _MAX_HEADER:
        raise CloudError(f"{path}: PLY header has no end_header")
    body_start = raw.find(b"\n", end) + 1
    if body_start == 0:
        raise CloudError(f"{path}: PLY header is truncated")
    fmt = ""
    elements: list[_Element] = []
    for line in raw[:end].decode("ascii", errors="replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            try:
                count = int(words[2])
            except ValueError:
                raise CloudError(f"{path}: bad element count in '{line}'") from None
            if count < 0:
                raise CloudError(f"{path}: negative element count in '{line}'")
            elements.append(_Element(words[1], count))
        elif words[0] == "property" and elements:
            if len(words) >= 2 and words[1] == "list":
                elements[-1].has_list = True
                continue
            if len(words) != 3 or words[1] not in _TYPES:
                raise CloudError(f"{path}: unsupported property '{line}'")
            if any(words[2] == p for p, _ in elements[-1].props):
                raise CloudError(f"{path}: PLY element '{elements[-1].name}' has property "
                                 f"'{words[2]}' twice")
            elements[-1].props.append((words[2], _TYPES[words[1]]))
        else:
            raise CloudError(f"{path}: unexpected PLY header line '{line}'")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise CloudError(f"{path}: unknown PLY format '{fmt}'")
    return fmt, elements, body_start


def read_ply(path: str | os.PathLike[str]) -> OrientedCloud:
    """Read an oriented cloud; :class:`CloudError` names what is wrong with the file."""
    name = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise CloudError(f"{name}: cannot read: {exc.strerror or exc}") from None
    fmt, elements, offset = _parse_header(raw, name)
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise CloudError(f"{name}: PLY has no vertex element")
    names = [p for p, _ in vertex.props]
    missing = [p for p in _REQUIRED if p not in names]
    if missing:
        what = "normals" if set(missing) <= {"nx", "ny", "nz"} else "positions"
        raise CloudError(f"{name}: PLY vertices have no {what} (missing {', '.join(missing)})")
    if vertex.has_list:
        raise CloudError(f"{name}: PLY vertex element has list properties")
    if fmt == "ascii":
        text = raw[offset:].decode("ascii", errors="replace").splitlines()
        skip = sum(e.count for e in elements[: elements.index(vertex)])
        rows = text[skip : skip + vertex.count]
        if len(rows) < vertex.count:
            raise CloudError(f"{name}: PLY is truncated ({len(rows)} of {vertex.count} vertices)")
        extra = [r for r in text[skip + vertex.count:] if r.strip()]
        if vertex is elements[-1] and extra:
            raise CloudError(f"{name}: PLY has {len(extra)} more rows than its {vertex.count} "
                             "vertices (a wrong vertex count?)")
        try:
            table = np.array([r.split()[: len(names)] for r in rows], dtype=np.float64)
        except ValueError:
            raise CloudError(f"{name}: PLY has malformed vertex rows") from None
        if table.shape != (vertex.count, len(names)):
            raise CloudError(f"{name}: PLY vertex rows have the wrong number of values")
        columns = {p: table[:, i] for i, p in enumerate(names)}
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        for e in elements[: elements.index(vertex)]:
            if e.has_list:
                raise CloudError(f"{name}: PLY element '{e.name}' with lists precedes vertices")
            offset += e.count * np.dtype([(p, endian + c) for p, c in e.props]).itemsize
        dtype = np.dtype([(p, endian + c) for p, c in vertex.props])
        if len(raw) < offset + vertex.count * dtype.itemsize:
            raise CloudError(f"{name}: PLY is truncated (fewer bytes than {vertex.count} vertices)")
        rest = len(raw) - offset - vertex.count * dtype.itemsize
        if vertex is elements[-1] and rest > 0:
            raise CloudError(f"{name}: PLY has {rest} bytes after its {vertex.count} vertices "
                             "(a wrong vertex count?)")
        data = np.frombuffer(raw, dtype=dtype, count=vertex.count, offset=offset)
        columns = {p: data[p].astype(np.float64) for p in names}
    points = np.column_stack([columns["x"], columns["y"], columns["z"]])
    normals = np.column_stack([columns["nx"], columns["ny"], columns["nz"]])
    try:
        return OrientedCloud(points, normals)
    except CloudError as exc:
        raise CloudError(f"{name}: {exc}") from None


def write_ply(path: str | os.PathLike[str], cloud: OrientedCloud, *, comment: str = "") -> None:
    """Write ``cloud`` as a binary little-endian PLY with double x y z nx ny nz."""
    dtype = np.dtype([(p, "<f8") for p in _REQUIRED])
    data = np.empty(len(cloud), dtype=dtype)
    for i, p in enumerate(_REQUIRED[:3]):
        data[p] = cloud.points[:, i]
        data["n" + p] = cloud.normals[:, i]
    header = ["ply", "format binary_little_endian 1.0"]
    header += [f"comment {line}" for line in comment.splitlines() if line]
    header += [f"element vertex {len(cloud)}"]
    header += [f"property double {p}" for p in _REQUIRED] + ["end_header", ""]
    Path(path).write_bytes("\n".join(header).encode("ascii") + data.tobytes())
