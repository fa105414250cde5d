"""The torch-free codec's batch downscale: bit-identical to resizing each crop alone, whatever path
(stacked view of the loop's buffer, concatenated copy, per image) the batch takes."""

import cv2
import numpy as np
import pytest

from refineany3d.decision.codec import downscale, preprocess, stackable, stacked_view


def crops(n: int, side: int = 336, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (side, side, 3), dtype=np.uint8) for _ in range(n)]


def reference(images, size: int) -> np.ndarray:
    """The per-image formula the models were trained with: INTER_AREA, then x / 255 in float32."""
    out = np.empty((len(images), 3, size, size), dtype=np.float32)
    for i, img in enumerate(images):
        small = img if img.shape[0] == size else cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
        out[i] = small.transpose(2, 0, 1)
    out *= 1.0 / 255.0
    return out


@pytest.mark.parametrize("size", [128, 96, 112, 64, 100, 336])
@pytest.mark.parametrize("threads", [1, 2])
def test_preprocess_equals_the_per_image_formula_bit_for_bit(size, threads):
    imgs = crops(9)
    assert np.array_equal(preprocess(imgs, size, threads), reference(imgs, size))


def test_the_stacked_path_is_taken_only_where_it_is_exact():
    assert stackable(crops(2), 128) and stackable(crops(2), 96)  # 21 / 8, 7 / 2
    assert not stackable(crops(2), 100)  # 3.36 is not a dyadic fraction
    assert not stackable(crops(1) + crops(1, side=200), 128)  # unequal shapes


def test_consecutive_views_of_one_buffer_are_read_without_a_copy():
    buf = np.stack(crops(6))  # (6, 336, 336, 3)
    views = [buf[k] for k in range(2, 5)]
    tall = stacked_view(views)
    assert tall is not None and tall.shape == (3 * 336, 336, 3) and np.shares_memory(tall, buf)
    assert np.array_equal(tall.reshape(3, 336, 336, 3), buf[2:5])
    assert stacked_view([buf[1], buf[3]]) is None  # not consecutive
    assert stacked_view([buf[3], buf[2]]) is None  # out of order
    assert stacked_view([c.copy() for c in views]) is None  # separate arrays: concatenated instead
    assert np.array_equal(downscale(views, 128, 2), downscale([v.copy() for v in views], 128, 1))


def test_downscale_restores_opencvs_thread_count():
    before = cv2.getNumThreads()
    downscale(crops(3), 128, threads=2)
    assert cv2.getNumThreads() == before
    assert downscale([], 128).shape == (0, 128, 128, 3)
