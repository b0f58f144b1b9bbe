"""Writes the openpi wire-format fixtures of crates/serve/tests/wire.rs.

The bytes come from openpi's own encoder (`openpi_client.msgpack_numpy`, PyPI openpi-client
0.1.2), so the Rust test checks our decoder and encoder against what openpi clients really send
and expect:
- openpi_request.msgpack: an observation message as a Python client packs it (uint8 images, a
  float64 state vector, nested maps, "/" keys, a NumPy scalar, a Python int seed, a string);
- openpi_reply.msgpack: the reply map for a known (2, 7) float32 action chunk and timings.

Run from the repository root:
    python3 -m venv /tmp/venv-openpi && /tmp/venv-openpi/bin/pip install openpi-client==0.1.2
    /tmp/venv-openpi/bin/python tools/golden/make_openpi_wire_fixtures.py
"""

import pathlib

import numpy as np
from openpi_client import msgpack_numpy

OUT = pathlib.Path("crates/serve/tests/fixtures")


def request():
    left = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    right = ((np.arange(4 * 6 * 3) * 3) % 256).astype(np.uint8).reshape(4, 6, 3)
    return {
        "observation/images/front_left": left,
        "observation": {
            "images": {"front_right": right},
            "state": np.linspace(-1.0, 1.0, 10),  # float64, as robot code often sends
        },
        "gripper_scalar": np.float32(0.25),
        "seed": 7,
        "prompt": "touch the red ball",
    }


def reply():
    actions = (np.arange(14, dtype=np.float32).reshape(2, 7) / 4.0 - 1.0).astype(np.float32)
    return {"actions": actions, "server_timing": {"infer_ms": 12.5, "prev_total_ms": 30.25}}


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    for name, message in [("openpi_request", request()), ("openpi_reply", reply())]:
        data = msgpack_numpy.packb(message)
        # The encoder's layout round-trips through openpi's decoder.
        back = msgpack_numpy.unpackb(data)
        assert set(back) == set(message), name
        (OUT / f"{name}.msgpack").write_bytes(data)
        print(f"{name}.msgpack: {len(data)} bytes")


if __name__ == "__main__":
    main()
