"""Reading scan files into one ``(N, k)`` float64 array, and writing PCD / PLY files.

The only I/O module of :mod:`sre`. :func:`read_scan` picks a reader by the file's
extension (case-insensitive):

========================  ===============================================================
extension                 content
========================  ===============================================================
``.pcd``                  PCD v0.5-v0.7, ``DATA ascii``, ``binary`` or ``binary_compressed``
                          (LZF); fields of any TYPE/SIZE/COUNT (F4 F8 I1..I8 U1..U8)
``.ply``                  ``ascii``, ``binary_little_endian``, ``binary_big_endian``;
                          the scalar properties of the ``vertex`` element
``.xyz`` ``.txt`` ``.csv``  whitespace- or comma-separated numbers, >= 3 columns, ``#``
                          comments, optional header row of column names
``.npy``                  (N, k >= 3) or (H, W, k >= 3) numeric array, or a structured
                          array with ``x``, ``y``, ``z`` fields
``.bin``                  KITTI / nuScenes raw little-endian float32 rows
========================  ===============================================================

Every reader returns x, y, z as the first three columns (metres, in the sensor's own
frame, as stored), then the file's extra fields in file order. Rows whose x, y or z is
not finite are dropped unless ``keep_nan=True``. A malformed or unreadable file raises
:class:`~sre.errors.ScanFormatError` (a ``ValueError``) whose message names the file
and the problem; a bad *argument* raises :class:`~sre.errors.InvalidInputError`.

PCD colour fields named ``rgb`` / ``rgba`` hold a packed ``0xAARRGGBB`` colour. They are
returned as that unsigned integer (exact in float64) whether the file stores them as
``F 4`` (PCL's ``PointXYZRGB``: the float's bit pattern) or ``U 4``.

References
----------
.. [1] PCL, "The PCD (Point Cloud Data) file format",
   https://pointclouds.org/documentation/tutorials/pcd_file_format.html
.. [2] G. Turk, "The PLY polygon file format", 1994.
.. [3] M. Lehmann, liblzf 3.6, ``lzf_d.c`` (the LZF format decoded by :func:`_lzf_decompress`).
"""

from __future__ import annotations

import io
import os
import struct
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError, ScanFormatError

__all__ = ["ScanFile", "read_scan", "write_pcd", "write_ply", "SUPPORTED_EXTENSIONS"]

#: Extensions :func:`read_scan` understands (compared case-insensitively).
SUPPORTED_EXTENSIONS: tuple[str, ...] = (".pcd", ".ply", ".xyz", ".txt", ".csv", ".npy", ".bin")

#: Default column names of raw ``.bin`` scans, by number of float32 columns.
BIN_FIELDS: dict[int, tuple[str, ...]] = {
    4: ("x", "y", "z", "reflectance"),        # KITTI velodyne
    5: ("x", "y", "z", "intensity", "ring"),  # nuScenes LIDAR_TOP (*.pcd.bin)
}

_XYZ = ("x", "y", "z")
_PCD_COLOR_FIELDS = ("rgb", "rgba")
_PCD_HEADER_KEYS = ("VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT",
                    "VIEWPOINT", "POINTS", "DATA")
_PCD_DTYPES = {
    ("F", 4): "<f4", ("F", 8): "<f8",
    ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8",
    ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4", ("I", 8): "<i8",
}
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_PLY_COLOR_FIELDS = ("red", "green", "blue", "alpha")
_PRECISIONS = {"float32": ("<f4", "F", 4, "%.9g", "float"), "float64": ("<f8", "F", 8, "%.17g", "double")}


@dataclass(frozen=True, slots=True, eq=False)
class ScanFile:
    """A scan read from a file.

    Attributes
    ----------
    points : (N, k) ndarray of float64
        One row per point, k >= 3: columns x, y, z [m, as stored in the file's frame],
        then the extra fields named in `fields`. Rows with non-finite x/y/z were dropped
        unless ``read_scan(..., keep_nan=True)``.
    fields : tuple of k str
        Column names, e.g. ``("x", "y", "z", "intensity", "ring")``. A PCD field with
        COUNT c > 1 becomes c columns ``name_0 .. name_{c-1}``; unnamed columns of text
        and ``.npy`` files are ``col3, col4, ...`` (their 0-based column index).
    path : str
        The file that was read.
    organized_shape : (int, int) or None
        ``(height, width)`` of an organised (image-like) cloud: a PCD with HEIGHT > 1 or
        an (H, W, ...) ``.npy``; else None. Row ``r * width + c`` is pixel (r, c), so
        ``points.reshape(height, width, k)`` holds only when read with ``keep_nan=True``
        (dropping invalid pixels otherwise shortens `points`).
    """

    points: NDArray[np.float64]
    fields: tuple[str, ...]
    path: str
    organized_shape: tuple[int, int] | None = None

    @property
    def xyz(self) -> NDArray[np.float64]:
        """(N, 3) view of the x, y, z columns [m]."""
        return self.points[:, :3]

    def column(self, name: str) -> NDArray[np.float64]:
        """(N,) view of the column called `name`.

        Raises
        ------
        KeyError
            If the scan has no such column; the message lists the ones it has.
        """
        try:
            return self.points[:, self.fields.index(name)]
        except ValueError:
            raise KeyError(f"scan {self.path!r} has no column {name!r}; it has {list(self.fields)}") from None


# ----------------------------------------------------------------------------- read_scan


def read_scan(path: str | os.PathLike, *, bin_columns: int | None = None, keep_nan: bool = False) -> ScanFile:
    """Read a point cloud file into an (N, k) float64 array, x, y, z first.

    Parameters
    ----------
    path : str or os.PathLike
        File to read; its extension (case-insensitive) selects the format, one of
        :data:`SUPPORTED_EXTENSIONS` (see the module docstring).
    bin_columns : int, optional
        Only for ``.bin``: float32 values per point, >= 3. Default: 5 (nuScenes: x y z
        intensity ring) if the file name contains ``.pcd.bin``, else 4 (KITTI: x y z
        reflectance).
    keep_nan : bool, optional
        Keep rows whose x, y or z is NaN or infinite (default False: drop them). Use it
        to keep an organised cloud reshapable to `organized_shape`.

    Returns
    -------
    ScanFile
        ``points`` (N, k) float64, ``fields`` (k names), ``path``, ``organized_shape``.

    Raises
    ------
    ScanFormatError
        If the extension is not supported, or the file cannot be opened, is truncated,
        has a malformed header or body, or lacks x, y, z columns.
    InvalidInputError
        If `bin_columns` is not an int >= 3, or is given for a file that is not ``.bin``.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     path = pathlib.Path(tmp) / "scan.pcd"
    ...     write_pcd(path, [[0.5, 1.0, 2.0, 7.0], [np.nan, 0.0, 0.0, 1.0]],
    ...               fields=("x", "y", "z", "intensity"))
    ...     scan = read_scan(path)
    >>> scan.fields
    ('x', 'y', 'z', 'intensity')
    >>> scan.points
    array([[0.5, 1. , 2. , 7. ]])
    """
    p = os.fspath(path)
    if isinstance(p, bytes):
        p = os.fsdecode(p)
    ext = _extension(p)
    reader = _READERS.get(ext)
    if reader is None:
        raise ScanFormatError(
            f"{p}: unsupported scan file extension {ext or '(none)'!r}; supported: {', '.join(SUPPORTED_EXTENSIONS)}")
    if ext == ".bin":
        columns = _bin_columns(p, bin_columns)
    elif bin_columns is not None:
        raise InvalidInputError(f"`bin_columns` only applies to .bin files, got it for {p}", field="bin_columns")
    try:
        with open(p, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise ScanFormatError(f"{p}: cannot read scan file: {exc.strerror or exc}") from exc

    if ext == ".bin":
        points, names, shape = _read_bin(raw, p, columns)
    else:
        points, names, shape = reader(raw, p)
    points = np.asarray(points, dtype=np.float64)
    if not keep_nan and points.shape[0]:
        finite = np.isfinite(points[:, :3]).all(axis=1)
        if not finite.all():
            points = points[finite]
    return ScanFile(np.ascontiguousarray(points), tuple(names), p, shape)


def _extension(path: str) -> str:
    return os.path.splitext(path)[1].lower()


def _bin_columns(path: str, bin_columns: int | None) -> int:
    if bin_columns is None:
        return 5 if ".pcd.bin" in os.path.basename(path).lower() else 4
    if isinstance(bin_columns, bool) or not isinstance(bin_columns, (int, np.integer)) or bin_columns < 3:
        raise InvalidInputError(f"`bin_columns` must be an int >= 3, got {bin_columns!r}", field="bin_columns")
    return int(bin_columns)


_Parsed = tuple[NDArray, list[str], "tuple[int, int] | None"]


def _stack_columns(path: str, columns: list[tuple[str, NDArray]], n: int) -> tuple[NDArray, list[str]]:
    """Order named 1-D columns as x, y, z, then the rest in file order; check names."""
    names = [name for name, _ in columns]
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise ScanFormatError(f"{path}: duplicate field name {name!r}")
        seen.add(name)
    missing = [c for c in _XYZ if c not in seen]
    if missing:
        raise ScanFormatError(f"{path}: no {', '.join(missing)} field(s); fields are {names}")
    order = [names.index(c) for c in _XYZ] + [i for i, nm in enumerate(names) if nm not in _XYZ]
    out = np.empty((n, len(columns)), dtype=np.float64)
    for j, i in enumerate(order):
        out[:, j] = columns[i][1]
    return out, [names[i] for i in order]


# ----------------------------------------------------------------------------- PCD


@dataclass(frozen=True, slots=True)
class _PcdField:
    name: str
    type: str   # 'F', 'U' or 'I'
    size: int   # bytes per value
    count: int  # values per point

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(_PCD_DTYPES[(self.type, self.size)])

    @property
    def nbytes(self) -> int:
        return self.size * self.count


def _read_pcd(raw: bytes, path: str) -> _Parsed:
    header, data_start = _pcd_header(raw, path)
    fields, width, height, n, data = _pcd_layout(header, path)
    body = memoryview(raw)[data_start:]
    row_bytes = sum(f.nbytes for f in fields)

    per_field: list[NDArray]  # (n, count) per field, file dtype
    if data == "ascii":
        per_field = _pcd_ascii_body(body, path, fields, n)
    elif data == "binary":
        need = n * row_bytes
        if len(body) < need:
            raise ScanFormatError(
                f"{path}: binary PCD data is truncated: header says {n} points x {row_bytes} bytes = {need} bytes, "
                f"file has {len(body)} bytes after the header")
        offsets = np.cumsum([0] + [f.nbytes for f in fields[:-1]]).tolist()
        row = np.dtype({"names": [f"f{i}" for i in range(len(fields))],
                        "formats": [(f.dtype, (f.count,)) for f in fields],
                        "offsets": offsets, "itemsize": row_bytes})
        table = np.frombuffer(body, dtype=row, count=n)
        per_field = [table[f"f{i}"] for i in range(len(fields))]
    else:  # binary_compressed
        if len(body) < 8:
            raise ScanFormatError(f"{path}: binary_compressed PCD data is truncated: no size words after the header")
        compressed_size, uncompressed_size = struct.unpack_from("<II", body, 0)
        if len(body) - 8 < compressed_size:
            raise ScanFormatError(
                f"{path}: binary_compressed PCD data is truncated: header says {compressed_size} compressed bytes, "
                f"file has {len(body) - 8}")
        if uncompressed_size != n * row_bytes:
            raise ScanFormatError(
                f"{path}: binary_compressed PCD says {uncompressed_size} uncompressed bytes, but {n} points x "
                f"{row_bytes} bytes = {n * row_bytes}")
        buf = _lzf_decompress(body[8:8 + compressed_size], uncompressed_size, path)
        per_field, offset = [], 0
        for f in fields:  # column-major: all of field 0, then all of field 1, ...
            per_field.append(np.frombuffer(buf, dtype=f.dtype, count=n * f.count, offset=offset).reshape(n, f.count))
            offset += n * f.nbytes

    columns: list[tuple[str, NDArray]] = []
    for f, values in zip(fields, per_field):
        if f.name == "_":  # padding
            continue
        if f.name in _PCD_COLOR_FIELDS and f.count == 1 and f.size == 4 and f.type == "F":
            values = _pcd_float_color_to_uint(values, binary=data != "ascii")
        elif data == "ascii" and f.dtype == np.float32:
            values = values.astype(np.float32)  # the value the field's type holds, as in a binary file
        if f.count == 1:
            columns.append((f.name, values[:, 0]))
        else:
            columns.extend((f"{f.name}_{j}", values[:, j]) for j in range(f.count))
    points, names = _stack_columns(path, columns, n)
    return points, names, ((height, width) if height > 1 else None)


def _pcd_header(raw: bytes, path: str) -> tuple[dict[str, list[str]], int]:
    """Parse header lines up to and including DATA; return them and the body's offset."""
    header: dict[str, list[str]] = {}
    pos = 0
    while "DATA" not in header:
        nl = raw.find(b"\n", pos)
        end = len(raw) if nl < 0 else nl
        if pos >= len(raw):
            raise ScanFormatError(f"{path}: PCD header has no DATA line")
        try:
            line = raw[pos:end].decode("ascii").strip()
        except UnicodeDecodeError:
            raise ScanFormatError(f"{path}: not a PCD file: non-ASCII bytes in the header") from None
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        key = key.upper()
        if key not in _PCD_HEADER_KEYS:
            raise ScanFormatError(f"{path}: not a PCD file or bad header: unknown header line {line[:60]!r}")
        if key in header or (key in ("FIELDS", "COLUMNS") and ("FIELDS" in header or "COLUMNS" in header)):
            raise ScanFormatError(f"{path}: bad PCD header: {key} appears twice")
        header["FIELDS" if key == "COLUMNS" else key] = values
    return header, min(pos, len(raw))


def _pcd_layout(header: dict[str, list[str]], path: str) -> tuple[list[_PcdField], int, int, int, str]:
    def bad(msg: str) -> ScanFormatError:
        return ScanFormatError(f"{path}: bad PCD header: {msg}")

    def ints(key: str, default: list[int] | None = None) -> list[int]:
        if key not in header:
            if default is None:
                raise bad(f"no {key} line")
            return default
        try:
            values = [int(v) for v in header[key]]
        except ValueError:
            raise bad(f"{key} must be integers, got {' '.join(header[key])!r}") from None
        if any(v < 0 for v in values):
            raise bad(f"{key} must be >= 0, got {' '.join(header[key])!r}")
        return values

    names = header.get("FIELDS")
    if not names:
        raise bad("no FIELDS line")
    nf = len(names)
    sizes = ints("SIZE")
    types = [t.upper() for t in header.get("TYPE", [])]
    if "TYPE" not in header:
        raise bad("no TYPE line")
    counts = ints("COUNT", [1] * nf)
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != nf:
            raise bad(f"{nf} FIELDS but {len(values)} {key} entries")
    fields = []
    for name, t, s, c in zip(names, types, sizes, counts):
        if (t, s) not in _PCD_DTYPES:
            raise bad(f"field {name!r} has TYPE {t} SIZE {s}; supported: F4 F8 U1 U2 U4 U8 I1 I2 I4 I8")
        if c < 1:
            raise bad(f"field {name!r} has COUNT {c}; must be >= 1")
        fields.append(_PcdField(name, t, s, c))

    def one(key: str) -> int | None:
        if key not in header:
            return None
        values = ints(key)
        if len(values) != 1:
            raise bad(f"{key} must be one integer, got {' '.join(header[key])!r}")
        return values[0]

    width, height, n = one("WIDTH"), one("HEIGHT"), one("POINTS")
    height = 1 if height is None else height
    if width is None:
        if n is None:
            raise bad("no WIDTH or POINTS line")
        width = n // height if height else 0
    if n is None:
        n = width * height
    if width * height != n:
        raise bad(f"WIDTH x HEIGHT = {width} x {height} != POINTS {n}")
    data = " ".join(header["DATA"]).lower()
    if data not in ("ascii", "binary", "binary_compressed"):
        raise bad(f"DATA must be ascii, binary or binary_compressed, got {data!r}")
    return fields, width, height, n, data


def _pcd_ascii_body(body: memoryview, path: str, fields: list[_PcdField], n: int) -> list[NDArray]:
    per_row = sum(f.count for f in fields)
    tokens = bytes(body).split()
    if len(tokens) != n * per_row:
        raise ScanFormatError(
            f"{path}: ascii PCD body has {len(tokens)} values, header says {n} points x {per_row} = {n * per_row}")
    try:
        table = np.array(tokens, dtype=np.bytes_).astype(np.float64).reshape(n, per_row)
    except ValueError as exc:
        raise ScanFormatError(f"{path}: ascii PCD body has a non-numeric value: {exc}") from exc
    starts = np.cumsum([0] + [f.count for f in fields]).tolist()
    return [table[:, starts[i]:starts[i + 1]] for i in range(len(fields))]


def _pcd_float_color_to_uint(values: NDArray, *, binary: bool) -> NDArray:
    """Packed colour of a ``TYPE F SIZE 4`` rgb/rgba field as a uint32 0xAARRGGBB value.

    Binary bodies hold the colour's bit pattern in a float32. PCL writes it in ascii
    bodies as the unsigned integer itself; older ascii files print the float, which is
    recognised by not being a whole number in [0, 2**32).
    """
    if binary:
        return np.ascontiguousarray(values, dtype="<f4").view("<u4")
    v = np.asarray(values, dtype=np.float64)
    as_int = np.isfinite(v) & (v >= 0) & (v < 2.0**32) & (v == np.round(v))
    if as_int.all():
        return v
    return v.astype("<f4").view("<u4")


def _lzf_decompress(data: bytes | memoryview, size: int, path: str = "<buffer>") -> bytearray:
    """Decode a raw LZF stream (liblzf ``lzf_decompress``, no framing) of known output size.

    Parameters
    ----------
    data : bytes-like
        The compressed stream: a sequence of tokens. A control byte ``c < 32`` starts a
        literal run of ``c + 1`` bytes; otherwise ``c >> 5`` (7 = read one more length
        byte and add it) plus 2 is the length of a back-reference whose distance is
        ``((c & 31) << 8 | next byte) + 1`` bytes behind the output position.
    size : int
        Exact length of the decoded output, in bytes.
    path : str, optional
        File name for error messages.

    Returns
    -------
    bytearray
        The `size` decoded bytes.

    Raises
    ------
    ScanFormatError
        If the stream is corrupt: it points before the start of the output, overruns
        `size`, or ends early or late.

    Notes
    -----
    Runs over tokens, not bytes: every token is one slice copy. A back-reference that
    overlaps its own output (distance < length) repeats its ``distance``-byte pattern.
    A 640 x 480 Kinect frame (~590k tokens) decodes in about 0.2 s.

    Examples
    --------
    >>> bytes(_lzf_decompress(bytes([2]) + b"abc" + bytes([0b100 << 5, 2]), 9))
    b'abcabcabc'
    """
    n = len(data)
    out = bytearray(size)
    mv = memoryview(out)
    ip = op = 0
    try:
        while ip < n:
            c = data[ip]
            if c < 32:  # literal run of c + 1 bytes
                ip += 1
                end = ip + c + 1
                nop = op + c + 1
                mv[op:nop] = data[ip:end]  # ValueError if the input or the output is too short
                op = nop
                ip = end
            else:  # back-reference
                ln = (c >> 5) + 2
                if ln == 9:
                    ip += 1
                    ln += data[ip]
                ref = op - ((c & 31) << 8) - data[ip + 1] - 1
                ip += 2
                if ref < 0:
                    raise ScanFormatError(
                        f"{path}: corrupt LZF stream: back-reference before the start of the output at byte {ip}")
                nop = op + ln
                if ref + ln <= op:
                    mv[op:nop] = mv[ref:ref + ln]
                else:  # overlapping: repeat the (op - ref)-byte pattern
                    mv[op:nop] = (out[ref:op] * (ln // (op - ref) + 1))[:ln]
                op = nop
    except (IndexError, ValueError) as exc:
        if isinstance(exc, ScanFormatError):
            raise
        raise ScanFormatError(
            f"{path}: corrupt LZF stream: token at byte {ip} runs past the end of the "
            f"{'input' if ip >= n or op < size else 'output'} ({n} compressed bytes, {size} expected out)") from exc
    finally:
        mv.release()
    if op != size:
        raise ScanFormatError(f"{path}: corrupt LZF stream: decoded {op} bytes, header says {size}")
    return out


# ----------------------------------------------------------------------------- PLY


@dataclass(frozen=True, slots=True)
class _PlyElement:
    name: str
    count: int
    # (name, dtype str) for scalars; (name, count dtype str, item dtype str) for lists
    props: tuple[tuple[str, ...], ...]

    @property
    def has_list(self) -> bool:
        return any(len(p) == 3 for p in self.props)


def _read_ply(raw: bytes, path: str) -> _Parsed:
    fmt, elements, data_start = _ply_header(raw, path)
    vertex_index = next((i for i, e in enumerate(elements) if e.name == "vertex"), None)
    if vertex_index is None:
        raise ScanFormatError(f"{path}: PLY has no 'vertex' element; elements are {[e.name for e in elements]}")
    vertex = elements[vertex_index]
    if vertex.has_list:
        raise ScanFormatError(f"{path}: PLY 'vertex' element has a list property; only scalar properties are supported")
    names = [p[0] for p in vertex.props]
    n = vertex.count
    endian = _PLY_FORMATS[fmt]

    if endian is None:  # ascii: one line per element row
        rows = raw[data_start:].splitlines()
        rows = [r for r in rows if r.strip()]
        start = sum(e.count for e in elements[:vertex_index])
        if len(rows) < start + n:
            raise ScanFormatError(
                f"{path}: ascii PLY is truncated: header says {start + n} rows up to the last vertex, "
                f"file has {len(rows)}")
        tokens = b" ".join(rows[start:start + n]).split()
        if len(tokens) != n * len(names):
            raise ScanFormatError(
                f"{path}: ascii PLY vertex rows hold {len(tokens)} values, expected {n} x {len(names)} properties")
        try:
            table = np.array(tokens, dtype=np.bytes_).astype(np.float64).reshape(n, len(names))
        except ValueError as exc:
            raise ScanFormatError(f"{path}: ascii PLY vertex rows have a non-numeric value: {exc}") from exc
        columns = [(name, table[:, j].astype(p[1]) if p[1] == "f4" else table[:, j])
                   for j, (name, p) in enumerate(zip(names, vertex.props))]
    else:
        offset = data_start
        for e in elements[:vertex_index]:
            offset = _ply_skip_element(raw, offset, e, endian, path)
        row = np.dtype([(f"p{j}", endian + p[1]) for j, p in enumerate(vertex.props)])
        if len(raw) - offset < n * row.itemsize:
            raise ScanFormatError(
                f"{path}: binary PLY is truncated: {n} vertices x {row.itemsize} bytes need {n * row.itemsize} bytes, "
                f"file has {max(len(raw) - offset, 0)} left")
        table = np.frombuffer(raw, dtype=row, count=n, offset=offset)
        columns = [(name, table[f"p{j}"]) for j, name in enumerate(names)]
    points, fields = _stack_columns(path, columns, n)
    return points, fields, None


def _ply_header(raw: bytes, path: str) -> tuple[str, list[_PlyElement], int]:
    if not raw.startswith(b"ply"):
        raise ScanFormatError(f"{path}: not a PLY file: it does not start with 'ply'")
    end = raw.find(b"end_header")
    if end < 0:
        raise ScanFormatError(f"{path}: bad PLY header: no 'end_header' line")
    nl = raw.find(b"\n", end)
    data_start = len(raw) if nl < 0 else nl + 1
    try:
        lines = raw[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise ScanFormatError(f"{path}: bad PLY header: non-ASCII bytes") from None
    fmt = None
    elements: list[tuple[str, int, list[tuple[str, ...]]]] = []
    for line in lines:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
                if fmt not in _PLY_FORMATS:
                    raise ScanFormatError(
                        f"{path}: unsupported PLY format {fmt!r}; supported: {', '.join(_PLY_FORMATS)}")
            elif words[0] == "element":
                count = int(words[2])
                if count < 0:
                    raise ValueError(count)
                elements.append((words[1], count, []))
            elif words[0] == "property":
                if not elements:
                    raise ScanFormatError(f"{path}: bad PLY header: property before any element: {line!r}")
                if words[1] == "list":
                    elements[-1][2].append((words[4], _PLY_TYPES[words[2]], _PLY_TYPES[words[3]]))
                else:
                    elements[-1][2].append((words[2], _PLY_TYPES[words[1]]))
            else:
                raise ScanFormatError(f"{path}: bad PLY header: unknown line {line!r}")
        except (IndexError, KeyError, ValueError) as exc:
            if isinstance(exc, ScanFormatError):
                raise
            raise ScanFormatError(f"{path}: bad PLY header line {line!r}") from exc
    if fmt is None:
        raise ScanFormatError(f"{path}: bad PLY header: no 'format' line")
    return fmt, [_PlyElement(nm, c, tuple(p)) for nm, c, p in elements], data_start


def _ply_skip_element(raw: bytes, offset: int, element: _PlyElement, endian: str, path: str) -> int:
    """Offset just past a binary element's rows (lists make rows variable-length)."""
    truncated = ScanFormatError(f"{path}: binary PLY is truncated inside element {element.name!r}")
    if not element.has_list:
        size = element.count * np.dtype([(f"p{j}", p[1]) for j, p in enumerate(element.props)]).itemsize
        if offset + size > len(raw):
            raise truncated
        return offset + size
    if element.count == 0:
        return offset
    # Fast path: every row's lists as long as the first row's (e.g. all triangles).
    fmt, pos, lengths = [], offset, []
    try:
        for p in element.props:
            if len(p) == 2:
                fmt.append((f"p{len(fmt)}", endian + p[1]))
                pos += np.dtype(p[1]).itemsize
            else:
                k = int(np.frombuffer(raw, dtype=endian + p[1], count=1, offset=pos)[0])
                lengths.append(len(fmt))
                fmt.append((f"p{len(fmt)}", endian + p[1]))
                fmt.append((f"p{len(fmt)}", endian + p[2], (k,)))
                pos += np.dtype(p[1]).itemsize + k * np.dtype(p[2]).itemsize
        row = np.dtype(fmt)
        if offset + element.count * row.itemsize <= len(raw):
            table = np.frombuffer(raw, dtype=row, count=element.count, offset=offset)
            first = [table[f"p{j}"][0] for j in lengths]
            if all((table[f"p{j}"] == v).all() for j, v in zip(lengths, first)):
                return offset + element.count * row.itemsize
        # Slow path: walk the rows.
        pos = offset
        for _ in range(element.count):
            for p in element.props:
                if len(p) == 2:
                    pos += np.dtype(p[1]).itemsize
                else:
                    k = int(np.frombuffer(raw, dtype=endian + p[1], count=1, offset=pos)[0])
                    pos += np.dtype(p[1]).itemsize + k * np.dtype(p[2]).itemsize
    except ValueError as exc:  # frombuffer past the end
        raise truncated from exc
    if pos > len(raw):
        raise truncated
    return pos


# ----------------------------------------------------------------------------- text, npy, bin


def _read_text(raw: bytes, path: str) -> _Parsed:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScanFormatError(f"{path}: not a text scan file: it is not UTF-8 text") from None
    lines = text.splitlines()
    data_lines = (i for i, ln in enumerate(lines) if ln.split("#", 1)[0].strip())
    first = next(data_lines, None)
    if first is None:
        raise ScanFormatError(f"{path}: no data rows")
    head = lines[first].split("#", 1)[0]
    delimiter = "," if "," in head else None
    tokens = [t.strip() for t in (head.split(",") if delimiter else head.split())]
    names: list[str] | None = None
    try:
        [float(t) for t in tokens]
    except ValueError:
        names = tokens  # a header row of column names
        if next(data_lines, None) is None:
            raise ScanFormatError(f"{path}: a header row but no data rows") from None
    try:
        table = np.loadtxt(io.StringIO(text), dtype=np.float64, delimiter=delimiter, comments="#",
                           skiprows=first + 1 if names else 0, ndmin=2)
    except ValueError as exc:
        raise ScanFormatError(f"{path}: malformed text scan: {exc}") from exc
    k = table.shape[1]
    if k < 3:
        raise ScanFormatError(f"{path}: text scan has {k} column(s); need >= 3 (x, y, z first)")
    if names is None:
        names = list(_XYZ) + [f"col{j}" for j in range(3, k)]
    elif len(names) != k:
        raise ScanFormatError(f"{path}: header row names {len(names)} columns, data rows have {k}")
    else:
        names = [nm.lower() if nm.lower() in _XYZ else nm for nm in names]
    points, fields = _stack_columns(path, [(nm, table[:, j]) for j, nm in enumerate(names)], table.shape[0])
    return points, fields, None


def _read_npy(raw: bytes, path: str) -> _Parsed:
    try:
        arr = np.load(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise ScanFormatError(f"{path}: not a readable .npy array: {exc}") from exc
    if not isinstance(arr, np.ndarray):
        raise ScanFormatError(f"{path}: expected one .npy array, got {type(arr).__name__} (an .npz archive?)")
    if arr.dtype.names is not None:
        if arr.ndim not in (1, 2):
            raise ScanFormatError(f"{path}: structured .npy array must be (N,) or (H, W), got shape {arr.shape}")
        shape = (int(arr.shape[0]), int(arr.shape[1])) if arr.ndim == 2 else None
        flat = arr.reshape(-1)
        columns = []
        for name in arr.dtype.names:
            sub = flat[name]
            if sub.dtype.kind not in "biuf":
                raise ScanFormatError(f"{path}: .npy field {name!r} has non-numeric dtype {sub.dtype}")
            sub = sub.reshape(len(flat), -1)
            if sub.shape[1] == 1:
                columns.append((name, sub[:, 0]))
            else:
                columns.extend((f"{name}_{j}", sub[:, j]) for j in range(sub.shape[1]))
        points, fields = _stack_columns(path, columns, len(flat))
        return points, fields, shape
    if arr.dtype.kind not in "iuf":
        raise ScanFormatError(f"{path}: .npy array has dtype {arr.dtype}; need an integer or float array")
    if arr.ndim not in (2, 3) or arr.shape[-1] < 3:
        raise ScanFormatError(
            f"{path}: .npy array has shape {arr.shape}; need (N, k) or (H, W, k) with k >= 3 columns (x, y, z first)")
    shape = (int(arr.shape[0]), int(arr.shape[1])) if arr.ndim == 3 else None
    k = arr.shape[-1]
    return arr.reshape(-1, k).astype(np.float64), list(_XYZ) + [f"col{j}" for j in range(3, k)], shape


def _read_bin(raw: bytes, path: str, columns: int) -> _Parsed:
    row_bytes = 4 * columns
    if len(raw) % row_bytes:
        raise ScanFormatError(
            f"{path}: {len(raw)} bytes is not a whole number of {columns}-column float32 rows ({row_bytes} bytes "
            f"each); pass bin_columns= if the file has another layout")
    points = np.frombuffer(raw, dtype="<f4").reshape(-1, columns)
    names = BIN_FIELDS.get(columns, _XYZ + tuple(f"col{j}" for j in range(3, columns)))
    return points, list(names), None


_READERS: dict[str, Callable[[bytes, str], _Parsed]] = {
    ".pcd": _read_pcd, ".ply": _read_ply, ".xyz": _read_text, ".txt": _read_text, ".csv": _read_text,
    ".npy": _read_npy, ".bin": _read_bin,
}


# ----------------------------------------------------------------------------- writers


def _check_points_fields(points: ArrayLike, fields: Sequence[str] | None) -> tuple[NDArray[np.float64], list[str]]:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise InvalidInputError(f"`points` must have shape (N, k) with k >= 3, got {pts.shape}", field="points")
    k = pts.shape[1]
    if fields is None:
        names = list(_XYZ) + [f"col{j}" for j in range(3, k)]
    else:
        names = [str(f) for f in fields]
        if len(names) != k:
            raise InvalidInputError(f"`fields` names {len(names)} columns, `points` has {k}", field="fields")
        if tuple(names[:3]) != _XYZ:
            raise InvalidInputError(f"`fields` must start with 'x', 'y', 'z', got {names[:3]}", field="fields")
        bad = [nm for nm in names if not nm or nm == "_" or any(ch.isspace() for ch in nm)]
        if bad or len(set(names)) != k:
            raise InvalidInputError(
                f"`fields` must be unique non-empty names without spaces (and not '_'), got {names}", field="fields")
    return pts, names


def _check_choice(name: str, value: str, choices: Sequence[str]) -> None:
    if value not in choices:
        raise InvalidInputError(f"`{name}` must be one of {', '.join(map(repr, choices))}, got {value!r}", field=name)


def _check_uint(pts: NDArray, j: int, name: str, top: float) -> None:
    col = pts[:, j]
    if not (np.isfinite(col) & (col >= 0) & (col < top) & (col == np.round(col))).all():
        raise InvalidInputError(f"column {name!r} must hold whole numbers in [0, {top:.0f})", field="points")


def write_pcd(path: str | os.PathLike, points: ArrayLike, fields: Sequence[str] | None = None,
              data: Literal["ascii", "binary"] = "binary", *,
              organized_shape: tuple[int, int] | None = None,
              precision: Literal["float32", "float64"] = "float32") -> None:
    """Write points to a PCD v0.7 file that :func:`read_scan` and PCL read back.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (overwritten).
    points : (N, k) array_like of float
        x, y, z [m] then k - 3 extra columns. NaN is written as ``nan``.
    fields : sequence of k str, optional
        Column names, starting with ``"x", "y", "z"``; default ``x y z col3 col4 ...``.
        Columns named ``rgb`` / ``rgba`` hold packed 0xAARRGGBB integers and are stored
        the PCL way (``rgb``: ``TYPE F`` with those bits, ``rgba``: ``TYPE U``, SIZE 4).
    data : {'ascii', 'binary'}, optional
        Body encoding (default 'binary').
    organized_shape : (int, int), optional
        ``(height, width)`` with ``height * width == N`` for an organised cloud; default
        ``(1, N)``.
    precision : {'float32', 'float64'}, optional
        Storage of the other columns: ``F 4`` (default, what PCL point types use) or ``F 8``.

    Raises
    ------
    InvalidInputError
        If `points` is not (N, k >= 3), `fields` is malformed, `data`, `precision` or
        `organized_shape` is invalid, or an rgb/rgba column is not whole numbers in [0, 2**32).
    """
    _check_choice("data", data, ("ascii", "binary"))
    _check_choice("precision", precision, tuple(_PRECISIONS))
    pts, names = _check_points_fields(points, fields)
    n = pts.shape[0]
    if organized_shape is None:
        height, width = 1, n
    else:
        try:
            height, width = (int(v) for v in organized_shape)
        except (TypeError, ValueError):
            raise InvalidInputError(f"`organized_shape` must be (height, width), got {organized_shape!r}",
                                    field="organized_shape") from None
        if height < 1 or width < 0 or height * width != n:
            raise InvalidInputError(f"`organized_shape` {organized_shape!r} does not hold {n} points",
                                    field="organized_shape")
    float_dtype, ftype, fsize, ffmt, _ = _PRECISIONS[precision]
    dtypes, types, sizes, fmts = [], [], [], []
    for j, name in enumerate(names):
        if name in _PCD_COLOR_FIELDS:
            _check_uint(pts, j, name, 2.0**32)
            dtypes.append("<u4"), types.append("F" if name == "rgb" else "U"), sizes.append(4), fmts.append("%d")
        else:
            dtypes.append(float_dtype), types.append(ftype), sizes.append(fsize), fmts.append(ffmt)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        f"FIELDS {' '.join(names)}\n"
        f"SIZE {' '.join(map(str, sizes))}\n"
        f"TYPE {' '.join(types)}\n"
        f"COUNT {' '.join('1' for _ in names)}\n"
        f"WIDTH {width}\n"
        f"HEIGHT {height}\n"
        "VIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {n}\n"
        f"DATA {data}\n"
    )
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        if data == "binary":
            fh.write(_structured(pts, dtypes).tobytes())
        else:
            np.savetxt(fh, _structured(pts, dtypes), fmt=fmts, delimiter=" ")


def write_ply(path: str | os.PathLike, points: ArrayLike, fields: Sequence[str] | None = None, *,
              data: Literal["ascii", "binary_little_endian"] = "binary_little_endian",
              precision: Literal["float32", "float64"] = "float32") -> None:
    """Write points as the ``vertex`` element of a PLY file (no faces).

    Parameters
    ----------
    path : str or os.PathLike
        Output file (overwritten).
    points : (N, k) array_like of float
        x, y, z [m] then k - 3 extra columns, each written as one vertex property.
    fields : sequence of k str, optional
        Property names, starting with ``"x", "y", "z"``; default ``x y z col3 ...``.
        Columns named ``red``, ``green``, ``blue``, ``alpha`` must be whole numbers in
        [0, 255] and are written as ``uchar``, as mesh viewers expect.
    data : {'binary_little_endian', 'ascii'}, optional
        PLY format (default binary little-endian).
    precision : {'float32', 'float64'}, optional
        Property type of the other columns: ``float`` (default) or ``double``.

    Raises
    ------
    InvalidInputError
        If `points`, `fields`, `data` or `precision` is invalid, or a colour column is
        not whole numbers in [0, 255].
    """
    _check_choice("data", data, ("ascii", "binary_little_endian"))
    _check_choice("precision", precision, tuple(_PRECISIONS))
    pts, names = _check_points_fields(points, fields)
    float_dtype, _, _, ffmt, ply_type = _PRECISIONS[precision]
    dtypes, types, fmts = [], [], []
    for j, name in enumerate(names):
        if name in _PLY_COLOR_FIELDS:
            _check_uint(pts, j, name, 256.0)
            dtypes.append("u1"), types.append("uchar"), fmts.append("%d")
        else:
            dtypes.append(float_dtype), types.append(ply_type), fmts.append(ffmt)
    header = "".join(
        ["ply\n", f"format {data} 1.0\n", "comment written by sre.io.write_ply\n", f"element vertex {len(pts)}\n"]
        + [f"property {t} {nm}\n" for t, nm in zip(types, names)] + ["end_header\n"])
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        if data == "binary_little_endian":
            fh.write(_structured(pts, dtypes).tobytes())
        else:
            np.savetxt(fh, _structured(pts, dtypes), fmt=fmts, delimiter=" ")


def _structured(pts: NDArray[np.float64], dtypes: list[str]) -> NDArray:
    table = np.empty(len(pts), dtype=[(f"c{j}", dt) for j, dt in enumerate(dtypes)])
    for j, dt in enumerate(dtypes):
        table[f"c{j}"] = pts[:, j]
    return table
