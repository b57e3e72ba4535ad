"""Write an example ``POST /v1/analyze`` body, for curl and for clients in other languages.

    python -m api.example_scan --format json > scan.json
    python -m api.example_scan --format msgpack --layers cost,known > scan.msgpack

The scan is analytic (no sensor model): a level floor 1.7 m below the sensor from 0.5 to
3 m ahead and a wall 3 m ahead with a 1 m wide doorway, points every 4 cm, in the sensor
frame; the sensor is 1.7 m above the base, the base at the origin. The same scan as the
C++ client's demo.

>>> body = example_request(layers=["cost"])
>>> body["points"]["dtype"], body["points"]["shape"], body["layers"]
('<f4', [13594, 3], ['cost'])
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import codec

__all__ = ["example_points", "example_request", "main"]

SENSOR_HEIGHT_M = 1.7
SPACING_M = 0.04


def example_points() -> NDArray[np.float32]:
    """(N, 3) float32: floor and a wall with a doorway, sensor frame [m]."""
    step = np.float32(SPACING_M)
    xs = np.arange(np.float32(0.5), np.float32(3.0), step, dtype=np.float32)
    ys = np.arange(np.float32(-2.5), np.float32(2.5) + step / 2, step, dtype=np.float32)
    fx, fy = np.meshgrid(xs, ys, indexing="ij")
    floor = np.column_stack([fx.ravel(), fy.ravel(), np.full(fx.size, -SENSOR_HEIGHT_M, np.float32)])
    zs = np.arange(np.float32(-SENSOR_HEIGHT_M), np.float32(0.5) + step / 2, step, dtype=np.float32)
    wy, wz = np.meshgrid(ys[np.abs(ys) >= 0.5], zs, indexing="ij")
    wall = np.column_stack([np.full(wy.size, 3.0, np.float32), wy.ravel(), wz.ravel()])
    return np.ascontiguousarray(np.concatenate([floor, wall]), dtype="<f4")


def example_request(*, binary: bool = True, layers: list[str] | None = None,
                    grid: dict[str, Any] | None = None) -> dict[str, Any]:
    """The request map (arrays encoded for msgpack if `binary`, else for JSON)."""
    body: dict[str, Any] = {
        "points": codec.encode_array(example_points(), binary=binary),
        "pose": {"position": [0.0, 0.0, 0.0], "orientation": [0.0, 0.0, 0.0, 1.0]},
        "sensor_to_base": {"position": [0.0, 0.0, SENSOR_HEIGHT_M], "rpy": [0.0, 0.0, 0.0]},
        "frame_id": "map",
    }
    if grid is not None:
        body["grid"] = grid
    if layers is not None:
        body["layers"] = layers
    return body


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m api.example_scan", description=__doc__.split("\n\n")[0])
    p.add_argument("--format", choices=("json", "msgpack"), default="json")
    p.add_argument("--layers", default=None, help="comma-separated layer names to ask for (default all)")
    p.add_argument("--out", default="-", help="file to write (default stdout)")
    args = p.parse_args(argv)
    binary = args.format == "msgpack"
    body = example_request(binary=binary, layers=args.layers.split(",") if args.layers else None)
    data = codec.dumps(body, codec.MSGPACK if binary else codec.JSON)
    if args.out == "-":
        sys.stdout.buffer.write(data)
    else:
        with open(args.out, "wb") as f:
            f.write(data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
