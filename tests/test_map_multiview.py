"""The multi-view sweep of a keyframe's depth: a textured wall seen by posed neighbours."""

from __future__ import annotations

import cv2
import numpy as np

from slam_prior.camera import Pinhole
from slam_prior.mapping.multiview import KeyframeSweep, SweepSettings, sweep_refine

CAMERA = Pinhole(150.0, 150.0, 79.5, 59.5, 160, 120)
WALL_Z = 2.0  # metres: a fronto-parallel wall in front of the keyframe
TEXTURE = cv2.resize(np.random.default_rng(0).uniform(0, 255, (40, 60)).astype(np.float32), (600, 400),
                     interpolation=cv2.INTER_CUBIC)  # grey values over the wall, 1 cm a texel


def view_of_wall(camera_x: float) -> np.ndarray:
    """Grey image of the wall from a camera at (camera_x, 0, 0) looking along +z (no rotation)."""
    u, v = np.meshgrid(np.arange(CAMERA.width, dtype=np.float32), np.arange(CAMERA.height, dtype=np.float32))
    x = (u - CAMERA.cx) / CAMERA.fx * WALL_Z + camera_x  # the wall point each pixel sees, metres
    y = (v - CAMERA.cy) / CAMERA.fy * WALL_Z
    return cv2.remap(TEXTURE, (x * 100 + 300).astype(np.float32), (y * 100 + 200).astype(np.float32),
                     cv2.INTER_LINEAR)


def translation(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


def test_a_noisy_start_is_brought_to_the_wall():
    keyframe = view_of_wall(0.0)
    neighbours = [(view_of_wall(x), np.linalg.inv(translation(x))) for x in (-0.3, 0.3)]  # T_nk
    v, u = np.mgrid[0 : CAMERA.height, 0 : CAMERA.width]
    start = WALL_Z * np.exp(0.06 * np.sin(u / 17.0) * np.cos(v / 13.0)).astype(np.float32)  # ±6 % smooth error
    refined = sweep_refine(start, keyframe, neighbours, CAMERA)
    kept = refined > 0
    assert kept.mean() > 0.8
    assert np.median(np.abs(np.log(start[kept] / WALL_Z))) > 0.02
    assert np.median(np.abs(np.log(refined[kept] / WALL_Z))) < 0.005
    assert np.quantile(np.abs(np.log(refined[kept] / WALL_Z)), 0.9) < 0.015


def test_what_no_view_confirms_is_left_out():
    keyframe = view_of_wall(0.0)
    flat = np.full_like(keyframe, 128.0)  # no texture: no correlation to score
    start = np.full(keyframe.shape, WALL_Z, np.float32)
    assert not sweep_refine(start, flat, [(flat, np.linalg.inv(translation(0.3)))], CAMERA).any()
    still = sweep_refine(start * 1.05, keyframe, [(keyframe, np.eye(4))], CAMERA)  # no baseline: no parallax
    assert not still.any()
    far_off = start * 1.4  # the truth lies outside the ±15 % band searched
    refined = sweep_refine(far_off, keyframe, [(view_of_wall(0.3), np.linalg.inv(translation(0.3)))], CAMERA)
    assert (refined > 0).mean() < 0.05
    settings = SweepSettings(neighbours=1)
    rgb = [np.repeat(view_of_wall(x).astype(np.uint8)[..., None], 3, axis=2) for x in (0.0, 0.3, 0.6)]
    poses = np.stack([translation(x) for x in (0.0, 0.3, 0.6)])  # T_wc
    sweep = KeyframeSweep(lambda k: rgb[k], poses, np.array([0, 0, 1]), CAMERA, settings)
    assert sweep.neighbours_of(1) == [0]  # keyframe 2 is of another tracking segment
    assert not sweep(2, start).any()  # no neighbour in its segment: nothing confirmed
    refined = sweep(0, start * 1.05)
    assert np.median(np.abs(np.log(refined[refined > 0] / WALL_Z))) < 0.005
