"""Writes crates/data/tests/fixtures/lerobot-v21: the lerobot-av1 fixture laid out as LeRobot v2.1.

LeRobot 0.4.4 writes only v3.0, so the v2.1 layout is made here from the v3.0 fixture: one
parquet file per episode (`data/chunk-000/episode_{index:06d}.parquet`, rows of that episode),
one AV1 file per episode and camera (`videos/chunk-000/<key>/episode_{index:06d}.mp4`,
re-encoded by PyAV with LeRobot's options, timestamps from 0), meta/episodes.jsonl,
meta/tasks.jsonl, meta/episodes_stats.jsonl and a v2.1 info.json. The result is then checked by
LeRobot's own converter (lerobot.datasets.v30.convert_dataset_v21_to_v30, which reads v2.1 with
LeRobot's legacy loaders) on a copy: it must convert without error.

Run from the repository root after make_lerobot_video_fixtures.py, with the same venv:
    .venv-lerobot/bin/python tools/golden/make_lerobot_v21_fixture.py
"""

import json
import pathlib
import shutil
import tempfile

import av
import numpy as np
import pyarrow.parquet as pq

FIXTURES = pathlib.Path("crates/data/tests/fixtures")
SRC = FIXTURES / "lerobot-av1"
OUT = FIXTURES / "lerobot-v21"
KEYS = ["observation.images.front_left", "observation.images.front_right"]


def decode(path):
    with av.open(str(path)) as c:
        return [(f.time, f.to_ndarray(format="rgb24")) for f in c.decode(video=0)]


def encode(path, frames, fps):
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as out:
        s = out.add_stream("libsvtav1", fps, options={"g": "2", "crf": "30", "preset": "12"})
        s.pix_fmt, s.height, s.width = "yuv420p", frames[0].shape[0], frames[0].shape[1]
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                out.mux(p)
        for p in s.encode():
            out.mux(p)


def main():
    shutil.rmtree(OUT, ignore_errors=True)
    info = json.loads((SRC / "meta/info.json").read_text())
    fps = info["fps"]
    data = pq.read_table(SRC / "data/chunk-000/file-000.parquet")
    episodes = pq.read_table(next((SRC / "meta/episodes").rglob("*.parquet"))).to_pylist()
    tasks = pq.read_table(SRC / "meta/tasks.parquet").to_pandas()
    videos = {k: decode(SRC / f"videos/{k}/chunk-000/file-000.mp4") for k in KEYS}
    (OUT / "meta").mkdir(parents=True)
    ep_index = data.column("episode_index").to_numpy()
    with open(OUT / "meta/episodes.jsonl", "w") as ej, open(OUT / "meta/episodes_stats.jsonl", "w") as sj:
        for ep in episodes:
            e = ep["episode_index"]
            rows = data.filter(ep_index == e)
            path = OUT / f"data/chunk-000/episode_{e:06d}.parquet"
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(rows, path)
            for k in KEYS:
                start = ep[f"videos/{k}/from_timestamp"]
                frames = [img for t, img in videos[k] if start - 1e-4 <= t < start + ep["length"] / fps - 1e-4]
                assert len(frames) == ep["length"], (k, e, len(frames))
                encode(OUT / f"videos/chunk-000/{k}/episode_{e:06d}.mp4", frames, fps)
            ej.write(json.dumps({"episode_index": e, "tasks": list(ep["tasks"]), "length": ep["length"]}) + "\n")
            state = np.array(rows.column("observation.state").to_pylist())
            sj.write(json.dumps({"episode_index": e, "stats": {"observation.state": {
                "min": state.min(0).tolist(), "max": state.max(0).tolist(), "mean": state.mean(0).tolist(),
                "std": state.std(0).tolist(), "count": [len(state)]}}}) + "\n")
    with open(OUT / "meta/tasks.jsonl", "w") as tj:
        for task, row in tasks.iterrows():
            tj.write(json.dumps({"task_index": int(row["task_index"]), "task": task}) + "\n")
    info.update({
        "codebase_version": "v2.1",
        "total_chunks": 1,
        "total_videos": len(KEYS) * len(episodes),
        "data_path": "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "video_path": "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
    })
    for k in ["data_files_size_in_mb", "video_files_size_in_mb"]:
        info.pop(k, None)
    (OUT / "meta/info.json").write_text(json.dumps(info, indent=4))
    shutil.copy(SRC / "meta/stats.json", OUT / "meta/stats.json")

    # LeRobot's own v2.1 reader (its converter) must accept it.
    from lerobot.datasets.v30.convert_dataset_v21_to_v30 import convert_dataset

    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(OUT, pathlib.Path(tmp) / "local/v21")
        convert_dataset("local/v21", root=pathlib.Path(tmp), push_to_hub=False, force_conversion=True)
        converted = pathlib.Path(tmp) / "local/v21"
        print("LeRobot converted it:", json.loads((converted / "meta/info.json").read_text())["codebase_version"])


if __name__ == "__main__":
    main()
