"""Place recognition (slam/places.py): Hamming quantisation against a brute-force popcount, tf-idf vectors by hand,
the shipped vocabulary, and the index: a place seen again is more similar than other places of the same street,
searches stay inside the asked range."""

from __future__ import annotations

import numpy as np
import pytest
from slam_scene import Street, pose

from slam_prior.slam.places import PlaceIndex, Vocabulary, bag_of_words, nearest_binary


def test_nearest_binary_word_is_the_smallest_popcount_of_the_xor():
    rng = np.random.default_rng(0)
    descriptors = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    words = rng.integers(0, 256, (40, 32), dtype=np.uint8)
    hamming = np.unpackbits(descriptors[:, None, :] ^ words[None, :, :], axis=2).sum(2)
    np.testing.assert_array_equal(hamming[np.arange(50), nearest_binary(descriptors, words)], hamming.min(1))
    assert np.array_equal(nearest_binary(words[[3, 7]], words), [3, 7])


def test_bag_of_words_is_the_unit_tf_idf_histogram():
    vocabulary = Vocabulary(np.zeros((4, 32), np.uint8), np.array([1.0, 2.0, 0.0, 0.5], np.float32))
    vector = bag_of_words(np.array([0, 0, 1, 2, 3, 3]), vocabulary)
    expected = np.array([2 * 1.0, 1 * 2.0, 0.0, 2 * 0.5])
    np.testing.assert_allclose(vector, expected / np.linalg.norm(expected), rtol=1e-6)
    assert not bag_of_words(np.zeros(0, int), vocabulary).any()  # an image without features matches nothing


def test_the_shipped_vocabulary_loads_and_a_bad_file_is_refused(tmp_path):
    vocabulary = Vocabulary.load()
    assert vocabulary.words.shape == (len(vocabulary.idf), 32) and vocabulary.words.dtype == np.uint8
    assert len(vocabulary.idf) >= 256 and np.all(vocabulary.idf >= 0)
    (tmp_path / "bad.npz").write_bytes(b"not a vocabulary")
    from slam_prior.errors import SlamPriorError
    with pytest.raises(SlamPriorError, match="place vocabulary"):
        Vocabulary.load(tmp_path / "bad.npz")


def test_a_place_seen_again_is_the_most_similar_and_searches_keep_to_their_range():
    street = Street(seed=7)
    index = PlaceIndex()
    zs = [0.0, 6.0, 12.0, 18.0, 24.0, 30.0]
    for k, z in enumerate(zs):
        index.add(k, street.render(pose(0.0, z))[0])
    index.add(len(zs), street.render(pose(0.4, 12.3, yaw=0.03))[0])  # back at z = 12 m, a little aside
    (best, score), *others = index.query(len(zs), 0, len(zs) - 1, 3)
    assert best == 2 and score > 0.3 and all(s < score for _, s in others)
    ((itself, score),) = index.query(2, 2, 2, 1)
    assert itself == 2 and score == pytest.approx(1.0, abs=1e-5)
    assert [k for k, _ in index.query(len(zs), 4, 5, 3)] in ([4, 5], [5, 4])  # only keyframes 4 and 5
    assert index.query(len(zs), 3, 2, 3) == []
    with pytest.raises(ValueError, match="added after"):
        index.add(len(zs) + 2, street.render(pose(0.0, 0.0))[0])


def test_features_of_two_views_of_a_place_match_where_they_should():
    street = Street(seed=7)
    index = PlaceIndex()
    index.add(0, street.render(pose(0.0, 10.0))[0])
    index.add(1, street.render(pose(0.0, 10.0))[0])
    a, b = index.matches(0, 1)
    assert len(a) > 100 and np.allclose(a, b)  # the same image: every feature its own match
    index.add(2, np.ascontiguousarray(street.render(pose(0.0, 10.0))[0][:, ::-1]))  # mirrored: another view
    a, b = index.matches(0, 2)
    assert np.mean(np.linalg.norm(a - b, axis=1) < 2.0) < 0.2  # its matches do not stay in place
