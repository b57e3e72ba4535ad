"""Tests of sre.io: every format against hand-built files with known contents.

The real scans in ``../shared/data`` (beside the repository) are optional: their tests
skip when the folder is absent.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

import numpy as np
import pytest

from sre.errors import InvalidInputError, ScanFormatError
from sre.io import SUPPORTED_EXTENSIONS, _lzf_decompress, read_scan, write_pcd, write_ply

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data (real scans) is absent")

F4 = "<f4"


# ----------------------------------------------------------------------------- helpers


def lzf_compress(data: bytes) -> bytes:
    """A small greedy LZF compressor (independent of the decoder under test).

    Emits literal runs of <= 32 bytes and back-references of 3..264 bytes at distances
    <= 8192, including overlapping ones (distance < length) for repeated patterns.
    """
    out, lit, table = bytearray(), bytearray(), {}
    i, n = 0, len(data)

    def flush() -> None:
        while lit:
            chunk = lit[:32]
            out.append(len(chunk) - 1)
            out.extend(chunk)
            del lit[:32]

    while i < n:
        key = data[i:i + 3]
        j = table.get(key) if len(key) == 3 else None
        if len(key) == 3:
            table[key] = i
        if j is not None and i - j <= 8192:
            ln = 3
            while i + ln < n and ln < 264 and data[j + ln] == data[i + ln]:
                ln += 1
            flush()
            dist, lcode = i - j - 1, ln - 2
            if lcode < 7:
                out += bytes([(lcode << 5) | (dist >> 8), dist & 0xFF])
            else:
                out += bytes([(7 << 5) | (dist >> 8), lcode - 7, dist & 0xFF])
            i += ln
        else:
            lit.append(data[i])
            i += 1
    flush()
    return bytes(out)


def pcd_header(fields, sizes, types, counts, width, height, data, points=None) -> bytes:
    return (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\nTYPE {' '.join(types)}\n"
        f"COUNT {' '.join(map(str, counts))}\nWIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {width * height if points is None else points}\nDATA {data}\n"
    ).encode()


def compressed_body(raw: bytes, compressed: bytes) -> bytes:
    return struct.pack("<II", len(compressed), len(raw)) + compressed


# Hand-built LZF stream and its decoded bytes, worked out by hand:
#   [7] "abcdefgh"      literal run of 8                        -> abcdefgh
#   [2<<5 | 0, 7]       back-ref len 4, distance 8 (no overlap)  -> abcd
#   [7<<5, 1, 0]        back-ref len 7+2+1 = 10, distance 1       -> dddddddddd (overlapping)
#   [1] "XY"            literal run of 2                        -> XY
#   [7<<5, 11, 1]       back-ref len 20, distance 2              -> XY x 10 (overlapping)
HAND_STREAM = (bytes([7]) + b"abcdefgh" + bytes([64, 7]) + bytes([224, 1, 0]) + bytes([1]) + b"XY"
               + bytes([224, 11, 1]))
HAND_DECODED = b"abcdefghabcd" + b"d" * 10 + b"XY" + b"XY" * 10


# ----------------------------------------------------------------------------- LZF


def test_lzf_hand_built_stream():
    assert bytes(_lzf_decompress(HAND_STREAM, len(HAND_DECODED))) == HAND_DECODED


def test_lzf_far_back_reference_uses_control_byte_high_bits():
    prefix = bytes(range(256)) + b"!"   # 257 bytes, so distance 257 reaches b"\x00\x01\x02"
    stream = bytes([31]) + prefix[:32]
    for k in range(32, 257, 32):
        chunk = prefix[k:k + 32]
        stream += bytes([len(chunk) - 1]) + chunk
    stream += bytes([(1 << 5) | 1, 0])  # len 3, distance ((1 << 8) | 0) + 1 = 257
    assert bytes(_lzf_decompress(stream, 260)) == prefix + b"\x00\x01\x02"


@pytest.mark.parametrize("kind", ["random", "repetitive", "nan_image"])
def test_lzf_round_trip_with_test_compressor(kind):
    rng = np.random.default_rng(7)
    if kind == "random":
        raw = rng.integers(0, 256, 5000, dtype=np.uint8).tobytes()
    elif kind == "repetitive":
        raw = (b"abc" * 500 + bytes(rng.integers(0, 4, 3000, dtype=np.uint8)) + b"\x00" * 3000)
    else:
        img = rng.normal(size=4000).astype(F4)
        img[500:2500] = np.nan
        raw = img.tobytes()
    compressed = lzf_compress(raw)
    assert bytes(_lzf_decompress(compressed, len(raw))) == raw


@pytest.mark.parametrize("stream, size, match", [
    (bytes([32, 0]), 3, "before the start"),                # back-reference with nothing decoded yet
    (bytes([7]) + b"abc", 8, "past the end"),               # literal run cut short
    (bytes([1]) + b"ab", 1, "past the end"),                # more output than announced
    (bytes([0]) + b"a" + bytes([224]), 9, "past the end"),  # long back-ref without its length byte
    (bytes([1]) + b"ab", 5, "decoded 2 bytes"),             # less output than announced
])
def test_lzf_corrupt_stream_raises(stream, size, match):
    with pytest.raises(ScanFormatError, match=match):
        _lzf_decompress(stream, size, "x.pcd")


# ----------------------------------------------------------------------------- PCD


def test_pcd_binary_compressed_hand_built(tmp_path):
    # Column-major body: x block, y block, z block (4 points, F4 each).
    one, two = struct.pack("<f", 1.0), struct.pack("<f", 2.0)
    five_six = struct.pack("<ff", 5.0, 6.0)
    stream = (bytes([3]) + one + bytes([224, 3, 3])         # x: 1.0, then len 12 at distance 4 (overlapping)
              + bytes([7]) + five_six + bytes([192, 7])     # y: 5, 6, then len 8 at distance 8 (no overlap)
              + bytes([3]) + two + bytes([224, 3, 3]))      # z: 2.0 x 4
    raw_size = 4 * 3 * 4
    path = tmp_path / "hand.pcd"
    path.write_bytes(pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 4, 1, "binary_compressed")
                     + struct.pack("<II", len(stream), raw_size) + stream)
    scan = read_scan(path)
    np.testing.assert_array_equal(scan.points, [[1, 5, 2], [1, 6, 2], [1, 5, 2], [1, 6, 2]])
    assert scan.fields == ("x", "y", "z")
    assert scan.organized_shape is None


def test_pcd_binary_compressed_mixed_fields_organised(tmp_path):
    rng = np.random.default_rng(0)
    h, w = 3, 4
    n = h * w
    x = rng.normal(size=n).astype(F4)
    x[[1, 6]] = np.nan
    y, z = rng.normal(size=n).astype(F4), np.full(n, 1.5, F4)
    rgb = rng.integers(0, 2**24, n).astype("<u4")
    normal = rng.normal(size=(n, 3)).astype("<f8")   # F 8 COUNT 3
    ring = rng.integers(0, 32, n).astype("<u2")
    pad = np.zeros((n, 3), "u1")                      # "_" padding field, SIZE 1 COUNT 3
    blocks = [rgb.view(F4), x, pad, y, z, normal, ring]  # rgb is stored as F 4 bits (PCL's PointXYZRGB)
    raw = b"".join(np.ascontiguousarray(b).tobytes() for b in blocks)
    path = tmp_path / "MIXED.PCD"  # upper-case extension
    path.write_bytes(pcd_header(["rgb", "x", "_", "y", "z", "normal", "ring"], [4, 4, 1, 4, 4, 8, 2],
                                "F F U F F F U".split(), [1, 1, 3, 1, 1, 3, 1], w, h, "binary_compressed")
                     + compressed_body(raw, lzf_compress(raw)))

    full = read_scan(path, keep_nan=True)
    assert full.fields == ("x", "y", "z", "rgb", "normal_0", "normal_1", "normal_2", "ring")
    assert full.organized_shape == (h, w)
    expected = np.column_stack([x, y, z, rgb, normal, ring]).astype(np.float64)
    np.testing.assert_array_equal(full.points, expected)
    assert full.points.reshape(h, w, -1).shape == (3, 4, 8)

    dropped = read_scan(path)
    np.testing.assert_array_equal(dropped.points, np.delete(expected, [1, 6], axis=0))
    assert dropped.organized_shape == (h, w)


def test_pcd_binary_all_types_count_and_padding(tmp_path):
    n = 3
    table = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f8"), ("pad", "V2"), ("i1", "i1"),
                               ("u1", "u1", (2,)), ("i2", "<i2"), ("u4", "<u4"), ("i8", "<i8"), ("u8", "<u8")])
    table["x"], table["y"], table["z"] = [0.5, np.inf, 2.5], [1, 2, 3], [-1, -2, -3]
    table["i1"], table["u1"] = [-128, 0, 127], [[0, 255], [1, 2], [3, 4]]
    table["i2"], table["u4"] = [-300, 0, 300], [0, 2**32 - 1, 7]
    table["i8"], table["u8"] = [-(2**40), 0, 2**40], [0, 1, 2**52]
    header = pcd_header("x y z _ a b c d e f".split(), [4, 4, 8, 1, 1, 1, 2, 4, 8, 8],
                        "F F F U I U I U I U".split(), [1, 1, 1, 2, 1, 2, 1, 1, 1, 1], n, 1, "binary")
    path = tmp_path / "types.pcd"
    path.write_bytes(header + table.tobytes())
    scan = read_scan(path, keep_nan=True)
    assert scan.fields == ("x", "y", "z", "a", "b_0", "b_1", "c", "d", "e", "f")
    np.testing.assert_array_equal(scan.points, [
        [0.5, 1, -1, -128, 0, 255, -300, 0, -(2**40), 0],
        [np.inf, 2, -2, 0, 1, 2, 0, 2**32 - 1, 0, 1],
        [2.5, 3, -3, 127, 3, 4, 300, 7, 2**40, 2**52],
    ])
    assert read_scan(path).points.shape == (2, 10)  # the +inf row is not finite: dropped


def test_pcd_ascii_count_padding_and_rgb(tmp_path):
    body = ("1.5 2 3 9 9 4294967295 10 11 7\n"
            "nan 0 0 9 9 255 20 21 8\n"
            "4 5 6 9 9 65280 30 31 9\n")
    path = tmp_path / "a.pcd"
    path.write_bytes(pcd_header("x y z _ rgb hist idx".split(), [4, 4, 4, 1, 4, 4, 4], "F F F U F F I".split(),
                                [1, 1, 1, 2, 1, 2, 1], 3, 1, "ascii") + body.encode())
    scan = read_scan(path)
    assert scan.fields == ("x", "y", "z", "rgb", "hist_0", "hist_1", "idx")
    # PCL writes an F-typed rgb field in ascii as its unsigned integer: kept as is.
    np.testing.assert_array_equal(scan.points, [[1.5, 2, 3, 4294967295, 10, 11, 7], [4, 5, 6, 65280, 30, 31, 9]])


def test_pcd_ascii_rgb_printed_as_float_is_reinterpreted(tmp_path):
    packed = 0x00FF8000
    as_float = float(np.array([packed], "<u4").view(F4)[0])  # a tiny denormal
    path = tmp_path / "old.pcd"
    path.write_bytes(pcd_header("x y z rgb".split(), [4] * 4, "FFFF", [1] * 4, 1, 1, "ascii")
                     + f"1 2 3 {as_float!r}\n".encode())
    assert read_scan(path).column("rgb")[0] == packed


@pytest.mark.parametrize("data", ["ascii", "binary"])
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_write_pcd_round_trip(tmp_path, data, precision):
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(6, 5))
    if precision == "float32":
        pts = pts.astype(F4).astype(np.float64)
    pts[:, 3] = rng.integers(0, 2**32, 6)   # rgba: packed integers
    pts[2, 0] = np.nan
    fields = ("x", "y", "z", "rgba", "intensity")
    path = tmp_path / f"rt_{data}.pcd"
    write_pcd(path, pts, fields, data, organized_shape=(2, 3), precision=precision)
    scan = read_scan(path, keep_nan=True)
    assert scan.fields == fields
    assert scan.organized_shape == (2, 3)
    np.testing.assert_array_equal(scan.points, pts)
    assert b"\nTYPE F F F U F\n" in path.read_bytes()


def test_write_pcd_rgb_is_stored_as_float_bits(tmp_path):
    path = tmp_path / "rgb.pcd"
    write_pcd(path, [[0, 0, 0, 0xA69D93]], fields=("x", "y", "z", "rgb"))
    raw = path.read_bytes()
    assert b"TYPE F F F F\n" in raw
    assert raw.endswith(struct.pack("<fffI", 0, 0, 0, 0xA69D93))
    assert read_scan(path).column("rgb")[0] == 0xA69D93


@pytest.mark.parametrize("kwargs, match", [
    ({"data": "binary_compressed"}, "`data` must be one of"),
    ({"precision": "float16"}, "`precision` must be one of"),
    ({"fields": ("x", "y")}, "names 2 columns"),
    ({"fields": ("y", "x", "z")}, "must start with 'x', 'y', 'z'"),
    ({"organized_shape": (2, 2)}, "does not hold 3 points"),
])
def test_write_pcd_rejects_bad_arguments(tmp_path, kwargs, match):
    with pytest.raises(InvalidInputError, match=match):
        write_pcd(tmp_path / "bad.pcd", np.zeros((3, 3)), **kwargs)


def test_write_pcd_rejects_non_integer_colour(tmp_path):
    with pytest.raises(InvalidInputError, match="'rgb' must hold whole numbers"):
        write_pcd(tmp_path / "bad.pcd", [[0, 0, 0, 0.5]], fields=("x", "y", "z", "rgb"))


def test_pcd_truncated_binary(tmp_path):
    path = tmp_path / "trunc.pcd"
    path.write_bytes(pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 10, 1, "binary") + bytes(100))
    with pytest.raises(ScanFormatError, match=r"trunc\.pcd: binary PCD data is truncated: .* 120 bytes, file has 100"):
        read_scan(path)


def test_pcd_truncated_compressed(tmp_path):
    raw = np.arange(12, dtype=F4).tobytes()
    comp = lzf_compress(raw)
    path = tmp_path / "trunc.pcd"
    path.write_bytes(pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 4, 1, "binary_compressed")
                     + compressed_body(raw, comp)[:-5])
    with pytest.raises(ScanFormatError, match="binary_compressed PCD data is truncated"):
        read_scan(path)


def test_pcd_compressed_size_mismatch(tmp_path):
    raw = np.arange(12, dtype=F4).tobytes()
    path = tmp_path / "size.pcd"
    path.write_bytes(pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 5, 1, "binary_compressed")
                     + compressed_body(raw, lzf_compress(raw)))
    with pytest.raises(ScanFormatError, match="says 48 uncompressed bytes, but 5 points x 12 bytes = 60"):
        read_scan(path)


@pytest.mark.parametrize("header, match", [
    (b"hello world\n", "unknown header line 'hello world'"),
    (b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\n", "no DATA line"),
    (b"VERSION 0.7\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n", "no FIELDS line"),
    (b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n", "3 FIELDS but 2 SIZE entries"),
    (b"FIELDS x y z\nSIZE 4 4 2\nTYPE F F F\nWIDTH 1\nDATA ascii\n", "TYPE F SIZE 2"),
    (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 2\nHEIGHT 2\nPOINTS 3\nDATA ascii\n", r"2 x 2 != POINTS 3"),
    (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH two\nDATA ascii\n", "WIDTH must be integers"),
    (b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA zip\n", "DATA must be ascii, binary or binary_comp"),
    (b"FIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nDATA ascii\n1 2 3\n", r"no x, y, z field"),
    (b"\xff\xfe\n", "non-ASCII"),
])
def test_pcd_bad_header(tmp_path, header, match):
    path = tmp_path / "bad.pcd"
    path.write_bytes(header)
    with pytest.raises(ScanFormatError, match=r"bad\.pcd: .*" + match):
        read_scan(path)


def test_pcd_ascii_wrong_value_count(tmp_path):
    path = tmp_path / "short.pcd"
    path.write_bytes(pcd_header("xyz", [4] * 3, "FFF", [1] * 3, 2, 1, "ascii") + b"1 2 3\n4 5\n")
    with pytest.raises(ScanFormatError, match=r"ascii PCD body has 5 values, header says 2 points x 3 = 6"):
        read_scan(path)


# ----------------------------------------------------------------------------- PLY

PLY_VERTS = np.array([[0.0, 1.0, 2.0, 10], [3.5, -4.0, 5.25, 20], [np.nan, 0, 0, 30], [6, 7, 8, 40]])


def ply_header(fmt: str, face_first: bool = False) -> bytes:
    vertex = ("element vertex 4\nproperty float x\nproperty float y\nproperty double z\n"
              "property uchar intensity\n")
    face = "element face 2\nproperty list uchar int vertex_indices\n"
    return (f"ply\nformat {fmt} 1.0\ncomment made by hand\n" + (face + vertex if face_first else vertex + face)
            + "element edge 1\nproperty int a\nproperty int b\nend_header\n").encode()


def test_ply_ascii_with_extra_property_and_face(tmp_path):
    body = "\n".join(" ".join(f"{v:g}" for v in row[:3]) + f" {int(row[3])}" for row in PLY_VERTS)
    path = tmp_path / "a.ply"
    path.write_bytes(ply_header("ascii") + body.encode() + b"\n3 0 1 2\n4 0 1 2 3\n0 1\n")
    scan = read_scan(path)
    assert scan.fields == ("x", "y", "z", "intensity")
    np.testing.assert_array_equal(scan.points, PLY_VERTS[[0, 1, 3]])


def test_ply_ascii_face_before_vertex(tmp_path):
    body = "\n".join(" ".join(f"{v:g}" for v in row) for row in PLY_VERTS)
    path = tmp_path / "f.ply"
    path.write_bytes(ply_header("ascii", face_first=True) + b"3 0 1 2\n4 0 1 2 3\n" + body.encode() + b"\n0 1\n")
    np.testing.assert_array_equal(read_scan(path, keep_nan=True).points, PLY_VERTS)


def _binary_ply_body(order: str, face_sizes: tuple[int, ...]) -> tuple[bytes, bytes]:
    vert = np.zeros(4, dtype=[("x", order + "f4"), ("y", order + "f4"), ("z", order + "f8"), ("i", "u1")])
    for j, name in enumerate(vert.dtype.names):
        vert[name] = PLY_VERTS[:, j]
    faces = b"".join(struct.pack(order + "B" + "i" * k, k, *range(k)) for k in face_sizes)
    return vert.tobytes(), faces


@pytest.mark.parametrize("fmt, order", [("binary_little_endian", "<"), ("binary_big_endian", ">")])
@pytest.mark.parametrize("face_sizes", [(3, 3), (3, 4)])  # equal lists (fast path), mixed (row walk)
@pytest.mark.parametrize("face_first", [False, True])
def test_ply_binary(tmp_path, fmt, order, face_sizes, face_first):
    vert, faces = _binary_ply_body(order, face_sizes)
    edge = struct.pack(order + "ii", 0, 1)
    path = tmp_path / "b.ply"
    path.write_bytes(ply_header(fmt, face_first) + (faces + vert if face_first else vert + faces) + edge)
    scan = read_scan(path, keep_nan=True)
    assert scan.fields == ("x", "y", "z", "intensity")
    np.testing.assert_array_equal(scan.points, PLY_VERTS)


@pytest.mark.parametrize("data", ["ascii", "binary_little_endian"])
@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_write_ply_round_trip(tmp_path, data, precision):
    rng = np.random.default_rng(5)
    pts = np.column_stack([rng.normal(size=(5, 3)), rng.integers(0, 256, (5, 3)), rng.normal(size=5)])
    if precision == "float32":
        pts = pts.astype(F4).astype(np.float64)
    fields = ("x", "y", "z", "red", "green", "blue", "quality")
    path = tmp_path / "rt.ply"
    write_ply(path, pts, fields, data=data, precision=precision)
    scan = read_scan(path)
    assert scan.fields == fields
    np.testing.assert_array_equal(scan.points, pts)
    assert b"property uchar red\n" in path.read_bytes()


@pytest.mark.parametrize("content, match", [
    (b"PLY\n", "does not start with 'ply'"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "no 'end_header'"),
    (b"ply\nformat binary_middle_endian 1.0\nend_header\n", "unsupported PLY format"),
    (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", "bad PLY header line"),
    (b"ply\nformat ascii 1.0\nelement face 0\nproperty list uchar int v\nend_header\n", "no 'vertex' element"),
    (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
     b"end_header\n1 2 3\n", "ascii PLY is truncated"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
     b"property float z\nend_header\n" + bytes(20), "binary PLY is truncated: 2 vertices x 12 bytes"),
    (b"ply\nformat binary_little_endian 1.0\nelement face 2\nproperty list uchar int v\nelement vertex 0\n"
     b"property float x\nproperty float y\nproperty float z\nend_header\n\x03" + bytes(4), "inside element 'face'"),
])
def test_ply_errors(tmp_path, content, match):
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    with pytest.raises(ScanFormatError, match=r"bad\.ply: .*" + match):
        read_scan(path)


# ----------------------------------------------------------------------------- text


@pytest.mark.parametrize("name, text", [
    ("a.xyz", "# comment\n1 2 3 7\n\n4\t5 6 8  # trailing comment\nnan 0 0 9\n"),
    ("a.txt", "1.0 2.0 3.0 7\n4e0 5 6 8\nnan 0 0 9\n"),
    ("a.csv", "1,2,3,7\n4, 5, 6, 8\nnan,0,0,9\n"),
])
def test_text_formats(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    scan = read_scan(path)
    assert scan.fields == ("x", "y", "z", "col3")
    np.testing.assert_array_equal(scan.points, [[1, 2, 3, 7], [4, 5, 6, 8]])
    assert read_scan(path, keep_nan=True).points.shape == (3, 4)


def test_csv_header_row_names_and_reorders_columns(tmp_path):
    path = tmp_path / "named.CSV"
    path.write_text("# exported\ntime,X,Y,Z,intensity\n0.1,1,2,3,50\n0.2,4,5,6,60\n")
    scan = read_scan(path)
    assert scan.fields == ("x", "y", "z", "time", "intensity")
    np.testing.assert_array_equal(scan.points, [[1, 2, 3, 0.1, 50], [4, 5, 6, 0.2, 60]])


@pytest.mark.parametrize("text, match", [
    ("1 2\n3 4\n", r"has 2 column\(s\); need >= 3"),
    ("1 2 3\n4 5\n", "malformed text scan"),
    ("# only comments\n\n", "no data rows"),
    ("x y z\n", "a header row but no data rows"),
    ("a b c\n1 2 3\n", "no x, y, z field"),
    ("x y z w\n1 2 3\n", "header row names 4 columns, data rows have 3"),
])
def test_text_errors(tmp_path, text, match):
    path = tmp_path / "bad.xyz"
    path.write_text(text)
    with pytest.raises(ScanFormatError, match=r"bad\.xyz: .*" + match):
        read_scan(path)


# ----------------------------------------------------------------------------- npy


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int16, np.uint8, ">f8"])
def test_npy_plain(tmp_path, dtype):
    arr = np.array([[1, 2, 3, 4], [5, 6, 7, 8]], dtype=dtype)
    np.save(tmp_path / "a.npy", arr)
    scan = read_scan(tmp_path / "a.npy")
    assert scan.fields == ("x", "y", "z", "col3")
    assert scan.points.dtype == np.float64
    np.testing.assert_array_equal(scan.points, arr.astype(np.float64))


def test_npy_organised_image(tmp_path):
    img = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    img[1, 2, 0] = np.nan
    np.save(tmp_path / "img.npy", img)
    full = read_scan(tmp_path / "img.npy", keep_nan=True)
    assert full.organized_shape == (2, 3)
    np.testing.assert_array_equal(full.points.reshape(2, 3, 3), img)
    assert read_scan(tmp_path / "img.npy").points.shape == (5, 3)


@pytest.mark.parametrize("shape", [(3,), (1, 3)])
def test_npy_structured(tmp_path, shape):
    arr = np.zeros(shape, dtype=[("t", "<f8"), ("x", "<f4"), ("y", "<f4"), ("z", "<i4"), ("n", "<f4", (2,))])
    arr["t"], arr["x"], arr["y"], arr["z"] = np.reshape([9, 8, 7], shape), 1.5, 2.5, np.reshape([1, 2, 3], shape)
    arr["n"] = [0.5, -0.5]
    np.save(tmp_path / "s.npy", arr)
    scan = read_scan(tmp_path / "s.npy")
    assert scan.fields == ("x", "y", "z", "t", "n_0", "n_1")
    np.testing.assert_array_equal(scan.points, [[1.5, 2.5, 1, 9, 0.5, -0.5], [1.5, 2.5, 2, 8, 0.5, -0.5],
                                                [1.5, 2.5, 3, 7, 0.5, -0.5]])
    assert scan.organized_shape == (None if len(shape) == 1 else shape)


@pytest.mark.parametrize("arr, match", [
    (np.zeros((5, 2)), r"shape \(5, 2\); need \(N, k\) or \(H, W, k\) with k >= 3"),
    (np.zeros(6), r"shape \(6,\)"),
    (np.zeros((2, 3), complex), "need an integer or float array"),
    (np.zeros(2, dtype=[("x", "f4"), ("y", "f4")]), "no z field"),
])
def test_npy_errors(tmp_path, arr, match):
    np.save(tmp_path / "bad.npy", arr)
    with pytest.raises(ScanFormatError, match=r"bad\.npy: .*" + match):
        read_scan(tmp_path / "bad.npy")


def test_npy_not_an_array(tmp_path):
    (tmp_path / "bad.npy").write_bytes(b"not numpy at all")
    with pytest.raises(ScanFormatError, match=r"bad\.npy: not a readable \.npy array"):
        read_scan(tmp_path / "bad.npy")


# ----------------------------------------------------------------------------- bin


def test_bin_kitti_default_four_columns(tmp_path):
    rows = np.array([[1, 2, 3, 0.25], [np.nan, 0, 0, 0.5], [4, 5, 6, 0.75]], F4)
    rows.tofile(tmp_path / "000001.bin")
    scan = read_scan(tmp_path / "000001.bin")
    assert scan.fields == ("x", "y", "z", "reflectance")
    np.testing.assert_array_equal(scan.points, rows[[0, 2]])


def test_bin_nuscenes_name_gives_five_columns(tmp_path):
    rows = np.array([[1, 2, 3, 40, 0], [4, 5, 6, 50, 31]], F4)
    rows.tofile(tmp_path / "sweep.PCD.BIN")
    scan = read_scan(tmp_path / "sweep.PCD.BIN")
    assert scan.fields == ("x", "y", "z", "intensity", "ring")
    np.testing.assert_array_equal(scan.points, rows)
    six = read_scan(tmp_path / "sweep.PCD.BIN", bin_columns=10)  # 2 rows of 5 read as 1 of 10
    assert six.fields == ("x", "y", "z") + tuple(f"col{j}" for j in range(3, 10))
    assert six.points.shape == (1, 10)


def test_bin_length_not_divisible(tmp_path):
    np.zeros(10, F4).tofile(tmp_path / "odd.bin")
    with pytest.raises(ScanFormatError, match=r"odd\.bin: 40 bytes is not a whole number of 4-column float32 rows"):
        read_scan(tmp_path / "odd.bin")


@pytest.mark.parametrize("name, value, match", [
    ("a.bin", 2, "must be an int >= 3"),
    ("a.bin", 4.0, "must be an int >= 3"),
    ("a.bin", True, "must be an int >= 3"),
    ("a.xyz", 4, "only applies to .bin files"),
])
def test_bin_columns_argument_errors(tmp_path, name, value, match):
    np.zeros(12, F4).tofile(tmp_path / name)
    with pytest.raises(InvalidInputError, match=match):
        read_scan(tmp_path / name, bin_columns=value)


# ----------------------------------------------------------------------------- dispatch


@pytest.mark.parametrize("name", ["scan.las", "scan"])
def test_unknown_extension_lists_supported(tmp_path, name):
    (tmp_path / name).write_bytes(b"")
    with pytest.raises(ScanFormatError, match=r"unsupported scan file extension .*supported: \.pcd, \.ply"):
        read_scan(tmp_path / name)
    assert set(SUPPORTED_EXTENSIONS) == {".pcd", ".ply", ".xyz", ".txt", ".csv", ".npy", ".bin"}


def test_missing_file(tmp_path):
    with pytest.raises(ScanFormatError, match=r"nope\.pcd: cannot read scan file"):
        read_scan(tmp_path / "nope.pcd")


def test_scanfile_column_and_xyz(tmp_path):
    np.save(tmp_path / "a.npy", np.array([[1.0, 2, 3, 4]]))
    scan = read_scan(str(tmp_path / "a.npy"))
    assert scan.path == str(tmp_path / "a.npy")
    np.testing.assert_array_equal(scan.xyz, [[1, 2, 3]])
    np.testing.assert_array_equal(scan.column("col3"), [4])
    with pytest.raises(KeyError, match="no column 'intensity'"):
        scan.column("intensity")


# ----------------------------------------------------------------------------- real scans


KINECT = ["pcl_office1.pcd", "pcl_five_people.pcd", "pcl_frame_20121214T142255.814212.pcd",
          "pcl_frame_20121214T142256.068683.pcd", "pcl_frame_20121214T142256.332395.pcd"]


@needs_data
@pytest.mark.parametrize("name", KINECT)
def test_real_kinect_pcd(name):
    import open3d as o3d

    path = DATA / name
    scan = read_scan(path)
    assert scan.organized_shape == (480, 640)
    assert scan.fields[:3] == ("x", "y", "z") and scan.fields[3] in ("rgb", "rgba")
    full = read_scan(path, keep_nan=True)
    assert full.points.shape == (480 * 640, 4)
    assert len(scan.points) == np.isfinite(full.xyz).all(axis=1).sum()
    # open3d's own (C++) PCD reader gives the same xyz and colours.
    ref = o3d.io.read_point_cloud(str(path), remove_nan_points=True, remove_infinite_points=True)
    np.testing.assert_array_equal(scan.xyz, np.asarray(ref.points))
    packed = scan.points[:, 3].astype(np.uint32)
    rgb = np.column_stack([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255]) / 255.0
    np.testing.assert_allclose(rgb, np.asarray(ref.colors), atol=1e-12)


@needs_data
@pytest.mark.parametrize("name, finite", [("pcl_office1.pcd", 254_456), ("pcl_five_people.pcd", 239_075)])
def test_real_kinect_finite_counts(name, finite):
    assert read_scan(DATA / name).points.shape == (finite, 4)


@needs_data
def test_real_kinect_decode_is_token_fast():
    # 0.2 s here; a per-byte Python loop takes several seconds. The bound is loose for busy CI machines.
    t0 = time.perf_counter()
    read_scan(DATA / "pcl_office1.pcd")
    assert time.perf_counter() - t0 < 1.0


@needs_data
def test_real_kitti_bin():
    scan = read_scan(DATA / "kitti_000008.bin")
    assert scan.points.shape == (17_238, 4)
    assert scan.fields == ("x", "y", "z", "reflectance")
    assert 0.0 <= scan.column("reflectance").min() and scan.column("reflectance").max() <= 1.0


@needs_data
def test_real_nuscenes_bin():
    scan = read_scan(DATA / "nuscenes_lidar_top.pcd.bin")
    assert scan.points.shape == (34_688, 5)
    ring = scan.column("ring")
    assert ring.min() >= 0 and ring.max() <= 31
    np.testing.assert_array_equal(ring, np.round(ring))
