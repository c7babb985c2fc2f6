"""Training shards: many short synthetic clips with varied cameras, for the depth-normal trainer.

Layout of `out_dir`:

    clip_00000.npz, clip_00001.npz, …   one clip each (numpy savez_compressed)
    index.json                          {"format": FORMAT, "seed": S, "frames_per_clip": F,
                                         "clips": [{"file", "scene", "seed", "start", "stride",
                                                    "width", "height", "fx", "fy", "cx", "cy"}, …]}

Arrays in a clip file (F frames of H×W):

    rgb       F×H×W×3 uint8
    depth     F×H×W   float32 z-depth, metres, 0 = no hit
    normal    F×H×W×3 float16 unit camera-frame normals facing the camera, 0 = no hit
    semantic  F×H×W   uint8 class ids (slam_prior.synthetic.CLASS_NAMES)
    K         3×3     float64 intrinsics in pixels of these images
    pose      F×4×4   float64 T_wc camera-to-world
    timestamp F       float64 seconds

Cameras: focal length log-uniform in [250, 2000] px, image sizes of KITTI-like (3.3:1), 4:3 and
16:9 aspect ratios. Driving clips are rendered with sun shadows. Clips are written atomically in
order and `index.json` after each one, so a rerun with the same arguments skips finished clips.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write, atomic_write_text
from slam_prior.io.shard_format import FORMAT, INDEX_FILE
from slam_prior.progress import Progress
from slam_prior.synthetic.sequence import make_sequence

IMAGE_SIZES = ((640, 192), (512, 160), (640, 480), (512, 384), (320, 240), (640, 360), (512, 288))
FOCAL_RANGE = (250.0, 2000.0)  # pixels
MAX_START = {"driving": 400, "indoor": 300}  # frames: clips start at varied places of their scene


def clip_plan(seed: int, n_clips: int, frames_per_clip: int) -> list[dict]:
    """The camera, scene and frame window of every clip, drawn from `seed`."""
    rng = np.random.default_rng([int(seed), 7])
    plan = []
    for c in range(n_clips):
        scene = "driving" if rng.random() < 0.5 else "indoor"
        width, height = IMAGE_SIZES[int(rng.integers(len(IMAGE_SIZES)))]
        fx = float(np.exp(rng.uniform(*np.log(FOCAL_RANGE))))
        plan.append({
            "file": f"clip_{c:05d}.npz", "scene": scene, "seed": int(rng.integers(2**31)),
            "start": int(rng.integers(MAX_START[scene])), "stride": int(rng.integers(1, 4)),
            "width": width, "height": height, "fx": fx,
        })
    return plan


def write_training_shards(out_dir: str | Path, n_clips: int, frames_per_clip: int, seed: int = 0,
                          progress: bool = True) -> Path:
    """Write `n_clips` clips of `frames_per_clip` frames (see the module docstring); return index.json."""
    if n_clips < 1 or frames_per_clip < 1:
        raise SlamPriorError(f"training shards: need n_clips ≥ 1 and frames_per_clip ≥ 1, got {n_clips}, "
                             f"{frames_per_clip}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    index_path = out_dir / INDEX_FILE
    index = {"format": FORMAT, "seed": int(seed), "frames_per_clip": int(frames_per_clip), "clips": []}
    written = {}
    if index_path.is_file():
        previous = json.loads(index_path.read_text())
        if {k: previous.get(k) for k in ("format", "seed", "frames_per_clip")} != {
                k: index[k] for k in ("format", "seed", "frames_per_clip")}:
            raise SlamPriorError(f"{index_path}: shards of other settings are here; choose another folder or delete it")
        written = {entry["file"]: entry for entry in previous["clips"]}
    for entry in Progress(clip_plan(seed, n_clips, frames_per_clip), desc="shards", unit="clip", enabled=progress):
        path = out_dir / entry["file"]
        if path.is_file() and entry["file"] in written:  # finished by an earlier run: not even the scene is built
            index["clips"].append(written[entry["file"]])
            continue
        frames = entry["start"] + entry["stride"] * (frames_per_clip - 1) + 1
        sequence = make_sequence(entry["scene"], frames=frames, seed=entry["seed"], width=entry["width"],
                                 height=entry["height"], fx=entry["fx"], shadows=entry["scene"] == "driving")
        k = sequence.intrinsics
        entry.update(fy=k.fy, cx=k.cx, cy=k.cy)
        if not path.is_file():
            clip = [sequence[i] for i in range(entry["start"], frames, entry["stride"])]
            arrays = {
                "rgb": np.stack([f.rgb for f in clip]),
                "depth": np.stack([f.gt_depth for f in clip]),
                "normal": np.stack([f.gt_normal for f in clip]).astype(np.float16),
                "semantic": np.stack([f.gt_semantic for f in clip]),
                "K": k.K,
                "pose": np.stack([f.gt_pose for f in clip]),
                "timestamp": np.array([f.timestamp for f in clip]),
            }
            atomic_write(path, lambda tmp, arrays=arrays: np.savez_compressed(tmp, **arrays))
        index["clips"].append(entry)
        atomic_write_text(index_path, json.dumps(index, indent=1) + "\n")
    return index_path
