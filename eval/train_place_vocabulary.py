"""Learn the place-recognition vocabulary (slam_prior/slam/places.py) on the synthetic world: ORB descriptors of
frames from driving and indoor sequences of seeds no benchmark uses, clustered by k-means (faiss) on their unpacked
bits, each centre rounded to the nearest binary word; the idf of each word over the training frames.

    .venv/bin/python eval/train_place_vocabulary.py --out slam_prior/assets/place_vocabulary.npz
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import cv2
import faiss
import numpy as np

from slam_prior.slam.places import Vocabulary, nearest_binary, orb_features, unpack_bits

SP = str(Path(sys.executable).with_name("slam-prior"))
SEQUENCES = [("driving", 201, 400), ("driving", 202, 400), ("driving", 203, 400), ("indoor", 201, 300),
             ("indoor", 202, 300)]  # (scene, seed, frames): benchmark drives use seeds 0-99


def training_images(root: Path, stride: int) -> list[Path]:
    images = []
    for scene, seed, frames in SEQUENCES:
        folder = root / f"{scene}_{seed}"
        if not (folder / "poses" / "00.txt").is_file():
            subprocess.run([SP, "-q", "synth", "--scene", scene, "--frames", str(frames), "--seed", str(seed),
                            "--out", str(folder)], check=True)
        images += sorted((folder / "sequences" / "00" / "image_2").glob("*.png"))[::stride]
    return images


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--words", type=int, default=1024)
    parser.add_argument("--stride", type=int, default=4, help="every n-th frame of each sequence")
    parser.add_argument("--data", type=Path, default=Path("runs/place_vocabulary"))
    parser.add_argument("--out", type=Path, default=Path("slam_prior/assets/place_vocabulary.npz"))
    args = parser.parse_args(argv)
    images = training_images(args.data, args.stride)
    per_image = [orb_features(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))[1] for p in images]
    descriptors = np.concatenate(per_image)
    print(f"{len(images)} images, {len(descriptors)} descriptors")
    kmeans = faiss.Kmeans(256, args.words, niter=25, seed=1, verbose=False)
    kmeans.train(unpack_bits(descriptors))
    words = np.packbits(kmeans.centroids > 0.5, axis=1)
    seen = np.zeros(args.words)
    for d in per_image:
        seen[np.unique(nearest_binary(d, words))] += 1
    idf = np.log(len(images) / np.maximum(seen, 1.0)).astype(np.float32)
    Vocabulary(words, idf).save(args.out)
    print(f"wrote {args.out}: {args.words} words, {int((seen == 0).sum())} unused")
    return 0


if __name__ == "__main__":
    sys.exit(main())
