"""Place recognition for loop candidates that the poses cannot find (a drift larger than the geometric search
radius): a bag of binary words per keyframe and an exact nearest-neighbour index over them.

A keyframe's vector is the tf-idf histogram of its ORB descriptors (OpenCV), each descriptor quantised to the
nearest word (Hamming distance) of a vocabulary learned on the synthetic world (eval/train_place_vocabulary.py,
shipped in slam_prior/assets/place_vocabulary.npz), L2-normalised; the similarity of two keyframes is the inner
product of their vectors (1: the same words in the same proportions), searched with faiss's exact flat index.
The keypoints and descriptors stay with the index, for matching two keyframes feature by feature.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import faiss
import numpy as np

from slam_prior.errors import SlamPriorError
from slam_prior.io.atomic import atomic_write

VOCABULARY = Path(__file__).resolve().parents[1] / "assets" / "place_vocabulary.npz"


@dataclass
class Vocabulary:
    words: np.ndarray  # (K, 32) uint8: 256-bit binary words
    idf: np.ndarray  # (K,) float32: log(images / images containing the word) over the training images

    @classmethod
    def load(cls, path: Path = VOCABULARY) -> Vocabulary:
        try:
            with np.load(path) as data:
                return cls(data["words"], data["idf"].astype(np.float32))
        except (OSError, KeyError, ValueError) as error:
            raise SlamPriorError(f"place vocabulary {path}: cannot be read ({error}); reinstall slam_prior or "
                                 "run eval/train_place_vocabulary.py") from error

    def save(self, path: Path) -> None:
        atomic_write(path, lambda tmp: np.savez(tmp, words=self.words, idf=self.idf))

    def quantise(self, descriptors: np.ndarray) -> np.ndarray:
        """Word index (N,) of each ORB descriptor (N, 32) uint8: the word at the smallest Hamming distance."""
        return nearest_binary(descriptors, self.words)


def unpack_bits(descriptors: np.ndarray) -> np.ndarray:
    """(N, 32) uint8 -> (N, 256) float32 of 0 / 1."""
    return np.unpackbits(descriptors, axis=1).astype(np.float32)


def nearest_binary(descriptors: np.ndarray, words: np.ndarray) -> np.ndarray:
    """Index (N,) of the word (K, 32) nearest to each descriptor (N, 32) in Hamming distance, through
    |a ⊕ b| = |a| + |b| − 2·a·b on the unpacked bits (one matrix product instead of N·K popcounts)."""
    a, b = unpack_bits(descriptors), unpack_bits(words)
    distance = b.sum(1)[None, :] - 2.0 * (a @ b.T)  # |a| is the same for every word
    return np.argmin(distance, axis=1)


def orb_features(gray: np.ndarray, features: int = 500) -> tuple[np.ndarray, np.ndarray]:
    """ORB keypoints (N, 2) float32 (x, y pixels) and descriptors (N, 32) uint8 of a grey image (uint8),
    N ≤ `features`."""
    keypoints, descriptors = cv2.ORB_create(nfeatures=features).detectAndCompute(gray, None)
    if descriptors is None:
        return np.zeros((0, 2), np.float32), np.zeros((0, 32), np.uint8)
    return np.array([k.pt for k in keypoints], np.float32), descriptors


def bag_of_words(words: np.ndarray, vocabulary: Vocabulary) -> np.ndarray:
    """Unit tf-idf vector (K,) float32 of word indices (N,); zeros for an image without descriptors."""
    counts = np.bincount(words, minlength=len(vocabulary.idf)).astype(np.float32)
    vector = counts * vocabulary.idf
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 0 else vector


class PlaceIndex:
    """Bag-of-words vectors of keyframes, added in buffer order, searched by similarity."""

    def __init__(self, vocabulary: Vocabulary | None = None, features: int = 500):
        self.vocabulary = vocabulary or Vocabulary.load()
        self.features = features
        self.index = faiss.IndexFlatIP(len(self.vocabulary.idf))
        self.keypoints: list[np.ndarray] = []  # per keyframe (N, 2) image pixels
        self.descriptors: list[np.ndarray] = []  # per keyframe (N, 32)

    def add(self, key: int, rgb: np.ndarray) -> None:
        """Index keyframe `key` (an RGB image (H, W, 3) uint8), which must be the next buffer index."""
        if key != self.index.ntotal:
            raise ValueError(f"place index: keyframe {key} added after {self.index.ntotal - 1}")
        keypoints, descriptors = orb_features(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), self.features)
        self.index.add(bag_of_words(self.vocabulary.quantise(descriptors), self.vocabulary)[None])
        self.keypoints.append(keypoints)
        self.descriptors.append(descriptors)

    def matches(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints (M, 2) of keyframe a and of keyframe b whose descriptors are each other's nearest (Hamming)."""
        found = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(self.descriptors[a], self.descriptors[b])
        return (self.keypoints[a][[m.queryIdx for m in found]].reshape(-1, 2),
                self.keypoints[b][[m.trainIdx for m in found]].reshape(-1, 2))

    def query(self, key: int, first: int, last: int, count: int) -> list[tuple[int, float]]:
        """The `count` keyframes in [first, last] most similar to indexed keyframe `key`: (keyframe, similarity),
        most similar first."""
        if last < first:
            return []
        params = faiss.SearchParameters(sel=faiss.IDSelectorRange(first, last + 1))
        scores, ids = self.index.search(self.index.reconstruct(key)[None], count, params=params)
        return [(int(i), float(s)) for i, s in zip(ids[0], scores[0], strict=True) if i >= 0]
