"""Write a synthetic sequence in the KITTI odometry layout (read back by the kitti_odometry loader).

    OUT/sequences/00/image_2/000000.png   RGB
    OUT/sequences/00/depth_2/000000.png   16-bit, metres × 256 (0 = no hit or beyond 255.99 m)
    OUT/sequences/00/normal_2/000000.png  16-bit RGB, camera-frame normals (slam_prior.io.images)
    OUT/sequences/00/semantic_2/000000.png 8-bit class ids (slam_prior.synthetic.CLASS_NAMES)
    OUT/sequences/00/calib.txt            P0..P3 = [K | 0] (one camera), Tr = identity
    OUT/sequences/00/times.txt            seconds
    OUT/sequences/00/mesh.ply             ground-truth mesh in the first camera's frame (as the poses)
    OUT/sequences/00/synthetic.json       the make_sequence arguments; under "truth" the camera height of a drive
    OUT/poses/00.txt                      KITTI poses, camera-to-first-camera

Every file is written atomically; a frame's RGB image is written last, so an interrupted run
keeps whole frames and a rerun with the same arguments continues where it stopped.
"""

from __future__ import annotations

import copy
import json
import logging
from pathlib import Path

import numpy as np
import open3d as o3d

from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write, atomic_write_text
from slam_prior.io.images import KITTI_DEPTH_SCALE, write_depth_png, write_label_png, write_normal_png, write_rgb
from slam_prior.io.trajectory import write_kitti
from slam_prior.progress import Progress
from slam_prior.synthetic.sequence import SyntheticSequence

log = logging.getLogger(__name__)

MAX_PNG_DEPTH = 65535 / KITTI_DEPTH_SCALE  # metres; deeper hits are stored as 0 (invalid), not clipped


def format_calib(sequence: SyntheticSequence) -> str:
    P = np.hstack([sequence.intrinsics.K, np.zeros((3, 1))]).ravel()
    row = " ".join(f"{x:.16e}" for x in P)  # 17 digits: the intrinsics read back exactly
    lines = [f"P{i}: {row}" for i in range(4)]
    lines.append("Tr: " + " ".join(f"{x:.12e}" for x in np.eye(4)[:3].ravel()))
    return "\n".join(lines) + "\n"


def _check_metadata(path: Path, sequence: SyntheticSequence) -> None:
    """Write the sequence's arguments and, under "truth", what they made that a run can be checked against (the
    camera height of a drive, m); refuse a folder that holds another sequence (files of older versions have
    no "truth")."""
    if path.is_file():
        try:
            written = json.loads(path.read_text())
        except (OSError, ValueError):
            written = None
        if not isinstance(written, dict) or {k: v for k, v in written.items() if k != "truth"} != sequence.config:
            raise SlamPriorError(f"{path}: this folder holds a different synthetic sequence; choose another output "
                                 "folder or delete it")
    truth = {} if sequence.camera_height is None else {"camera_height": round(sequence.camera_height, 6)}
    atomic_write_text(path, json.dumps({**sequence.config, "truth": truth}, indent=2, sort_keys=True) + "\n")


def synthetic_camera_height(folder: str | Path) -> float:
    """The true camera height (m) a drive's synthetic.json records in sequence folder `folder`."""
    path = Path(folder) / "synthetic.json"
    height = json.loads(path.read_text()).get("truth", {}).get("camera_height")
    if height is None:
        raise SlamPriorError(f"{path}: no camera height recorded (not a drive, or written by an older version); "
                             "render the drive again with `slam-prior synth --scene driving`")
    return float(height)


def write_kitti_layout(sequence: SyntheticSequence, out_root: str | Path, sequence_id: str = "00",
                       progress: bool = True) -> Path:
    """Write all frames, calibration, times, poses and the mesh; return the sequence folder."""
    out_root = Path(out_root)
    if out_root.exists() and not out_root.is_dir():
        raise SlamPriorError(f"{out_root}: exists and is not a folder; choose an output folder")
    folder = out_root / "sequences" / sequence_id
    folder.mkdir(parents=True, exist_ok=True)
    _check_metadata(folder / "synthetic.json", sequence)
    atomic_write_text(folder / "calib.txt", format_calib(sequence))
    atomic_write_text(folder / "times.txt", "".join(f"{t:.6e}\n" for t in sequence.trajectory.timestamps))
    relative = sequence.trajectory.relative_to_first()
    write_kitti(out_root / "poses" / f"{sequence_id}.txt", relative)
    mesh_path = folder / "mesh.ply"
    if not mesh_path.is_file():
        mesh = copy.deepcopy(sequence.mesh).transform(np.linalg.inv(sequence.trajectory.poses[0]))
        atomic_write(mesh_path, lambda tmp: _write_mesh(tmp, mesh))

    todo = [i for i in range(len(sequence)) if not (folder / "image_2" / f"{i:06d}.png").is_file()]
    if len(todo) < len(sequence):
        log.info("%s: %d of %d frames already written; rendering the rest", folder, len(sequence) - len(todo),
                 len(sequence))
    for i in Progress(todo, desc=f"synth {sequence.scene}", unit="frame", enabled=progress):
        frame = sequence[i]
        name = f"{i:06d}.png"
        depth = np.where(frame.gt_depth < MAX_PNG_DEPTH, frame.gt_depth, 0.0)
        write_depth_png(folder / "depth_2" / name, depth, KITTI_DEPTH_SCALE)
        write_normal_png(folder / "normal_2" / name, frame.gt_normal)
        write_label_png(folder / "semantic_2" / name, frame.gt_semantic)
        write_rgb(folder / "image_2" / name, frame.rgb)
    return folder


def _write_mesh(path: Path, mesh: o3d.geometry.TriangleMesh) -> None:
    if not o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False, compressed=False):
        raise SlamPriorError(f"{path}: Open3D could not write the mesh (disk full or no permission?)")
