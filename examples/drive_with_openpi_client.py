"""Drive `stereopolicy serve` from Python with openpi's own client, unchanged.

    pip install openpi-client==0.1.2 typing_extensions   # 0.1.2 imports typing_extensions without declaring it
    stereopolicy serve --checkpoint out/demo/stereo/checkpoint &
    python examples/drive_with_openpi_client.py --port 8000

Request keys (see crates/serve/src/mapping.rs): for each camera view V, either
`observation/images/V_left` and `observation/images/V_right` (uint8 HxWx3), or one side-by-side
frame `observation/images/V` (H x 2W x 3); `observation/state` (float vector). Images of
another size are resized by the server. Send {"reset": True} when an episode starts: the server
keeps the last To observations per connection. A reply holds `actions` (Ta, Da) float32, to be
executed in order, and `server_timing`.
"""

import argparse
import time

import numpy as np
from openpi_client import websocket_client_policy


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--api-key", default=None)
    parser.add_argument("--requests", type=int, default=5)
    args = parser.parse_args()

    policy = websocket_client_policy.WebsocketClientPolicy(args.host, args.port, api_key=args.api_key)
    meta = policy.get_server_metadata()
    print("server metadata:", {k: v for k, v in meta.items() if k != "config"})
    h, w = meta["image_size"]
    rng = np.random.default_rng(0)

    policy.infer({"reset": True})
    for i in range(args.requests):
        obs = {key.replace(".", "/", 1): rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for key in meta["image_keys"]}
        obs["observation/state"] = np.zeros(meta["state_dim"], dtype=np.float32)
        started = time.perf_counter()
        reply = policy.infer(obs)
        total_ms = (time.perf_counter() - started) * 1e3
        actions = reply["actions"]
        print(
            f"request {i}: actions {actions.shape} {actions.dtype}, first {np.round(actions[0], 3)}, "
            f"infer {reply['server_timing']['infer_ms']:.1f} ms, round trip {total_ms:.1f} ms"
        )


if __name__ == "__main__":
    main()
