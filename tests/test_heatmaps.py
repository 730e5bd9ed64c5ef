"""Heatmap codecs: encode -> decode round trips, masks, the pixel convention, line decoding."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pitchcal.models.heatmaps import (
    CodecConfig,
    KeypointCodec,
    LineCodec,
    refine_log_quadratic,
    resize_points,
)
from pitchcal.pitch import NUM_KEYPOINTS

WH = (480, 270)


def _random_points(rng: np.random.Generator, shape: tuple[int, ...], wh=WH) -> np.ndarray:
    return rng.uniform([-0.5, -0.5], [wh[0] - 0.5, wh[1] - 0.5], size=(*shape, 2))


def test_keypoint_encode_shapes_and_background() -> None:
    codec = KeypointCodec()
    kp = _random_points(np.random.default_rng(0), (3, 57))
    kp[0, 5] = np.nan
    enc = codec.encode(kp, WH)
    assert enc["heatmaps"].shape == (3, 58, 135, 240)
    assert enc["weights"].shape == (3, 58) and enc["visible"].shape == (3, 57)
    assert not bool(enc["visible"][0, 5]) and float(enc["heatmaps"][0, 5].max()) == 0.0
    bg = 1 - enc["heatmaps"][:, :57].amax(dim=1)
    torch.testing.assert_close(enc["heatmaps"][:, 57], bg)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), stride=st.sampled_from([1, 2, 4]), sigma=st.floats(1.0, 4.0))
def test_keypoint_round_trip_within_quarter_pixel(seed: int, stride: int, sigma: float) -> None:
    codec = KeypointCodec(CodecConfig(stride=stride, sigma=sigma))
    kp = _random_points(np.random.default_rng(seed), (2, 57), wh=(160, 90))
    enc = codec.encode(kp, (160, 90))
    pred, conf = codec.decode(enc["heatmaps"])
    assert np.abs(pred - kp).max() < 0.25
    assert float(conf.min()) > 0.6  # worst case: half a cell off on both axes at sigma 1


def test_decode_without_refinement_is_on_the_grid() -> None:
    codec = KeypointCodec(CodecConfig(refine="none"))
    kp = np.array([[[10.3, 20.7]] * 57])
    pred, _ = codec.decode(codec.encode(kp, WH)["heatmaps"])
    # cell centres are at input pixels 2i + 0.5
    assert np.allclose((pred - 0.5) % 2, 0)
    assert np.abs(pred - kp).max() <= 1.0 + 1e-6


def test_pixel_convention() -> None:
    codec = KeypointCodec(CodecConfig(stride=2))
    cells = codec.to_cells(torch.tensor([[0.5, 2.5], [-0.5, -0.5]]))
    torch.testing.assert_close(cells, torch.tensor([[0.0, 1.0], [-0.5, -0.5]]))
    torch.testing.assert_close(codec.to_pixels(cells), torch.tensor([[0.5, 2.5], [-0.5, -0.5]]))
    assert codec.heatmap_wh((481, 271)) == (241, 136)


def test_unknown_is_not_absent() -> None:
    codec = KeypointCodec()
    kp = np.full((1, 57, 2), np.nan)
    kp[0, 0] = (100.0, 100.0)
    known = np.ones((1, 57), dtype=bool)
    known[0, 1] = False
    enc = codec.encode(kp, WH, known)
    assert enc["weights"][0, 1] == 0 and enc["weights"][0, 2] == 1 and enc["weights"][0, 57] == 1
    assert bool(enc["visible"][0, 0]) and not bool(enc["visible"][0, 2])


def test_out_of_image_points_are_absent_unless_within_margin() -> None:
    kp = np.full((1, 57, 2), 50.0)
    kp[0, 0] = (-3.0, 50.0)
    assert not bool(KeypointCodec().encode(kp, WH)["visible"][0, 0])
    assert bool(KeypointCodec(CodecConfig(margin_px=3.0)).encode(kp, WH)["visible"][0, 0])


def test_refine_exact_on_border_peak() -> None:
    """A Gaussian peak just outside the map is recovered by the one-sided parabola."""
    xs = torch.arange(10.0)
    g = torch.exp(-((xs + 0.3) ** 2) / 8)[None, None, None, :].repeat(1, 1, 5, 1)
    x, _ = refine_log_quadratic(g.numpy(), np.array([[0]]), np.array([[2]]))
    assert abs(float(x[0, 0]) + 0.3) < 1e-4


def test_encode_rejects_bad_shape() -> None:
    with pytest.raises(ValueError, match=r"\(N, 57, 2\)"):
        KeypointCodec().encode(np.zeros((1, 56, 2)), WH)
    with pytest.raises(ValueError, match=r"\(N, 23, 2, 2\)"):
        LineCodec().encode(np.zeros((1, 23, 2)), WH)


def test_resize_points_matches_cv2_resize() -> None:
    import cv2

    yy, xx = np.mgrid[0:540, 0:960]
    img = np.exp(-((xx - 601.3) ** 2 + (yy - 300.0) ** 2) / (2 * 6.0**2)).astype(np.float32)
    small = cv2.resize(img, (480, 270), interpolation=cv2.INTER_AREA)
    ys, xs = np.nonzero(small)
    centroid = np.array([np.average(xs, weights=small[ys, xs]), np.average(ys, weights=small[ys, xs])])
    assert np.allclose(resize_points(np.array([601.3, 300.0]), (960, 540), (480, 270)), centroid, atol=1e-3)


def test_line_round_trip_and_line_equation() -> None:
    codec = LineCodec()
    rng = np.random.default_rng(1)
    lines = _random_points(rng, (4, 23, 2))
    far = np.linalg.norm(lines[:, :, 0] - lines[:, :, 1], axis=-1) > 40
    lines[~far] = np.nan
    enc = codec.encode(lines, WH)
    assert enc["heatmaps"].shape == (4, 23, 68, 120)
    assert torch.equal(enc["presence"].bool(), torch.from_numpy(far))
    dec = codec.decode(enc["heatmaps"])
    ends = dec["endpoints"]
    err = np.minimum(
        np.abs(ends - lines).max(axis=(-1, -2)), np.abs(ends - lines[:, :, ::-1]).max(axis=(-1, -2))
    )
    assert err[far].max() < 0.25
    hom = np.concatenate([ends, np.ones((*ends.shape[:-1], 1))], axis=-1)
    dist = np.einsum("nlk,nlpk->nlp", dec["lines"], hom)
    assert np.abs(dist[far]).max() < 1e-3
    assert (ends[..., 0, 0] <= ends[..., 1, 0]).all()


def test_line_presence_confidence() -> None:
    codec = LineCodec()
    dec = codec.decode(torch.zeros(1, 23, 10, 10), torch.full((1, 23), 2.0))
    np.testing.assert_allclose(dec["confidence"], 1 / (1 + np.exp(-np.full((1, 23), 2.0))), rtol=1e-6)


def test_blob_target_is_a_blurred_3x3_block_pinned() -> None:
    """The paper's first line target: the extremity cell and its 8 neighbours at the peak, blurred (sigma 1).

    Values at cell offsets from an extremity on a cell centre, by hand: ``b(d) = Φ(d + 1.5) − Φ(d − 1.5)``
    over ``b(0) = erf(1.5/√2) = 0.866386``: b(1)/b(0) = (0.993790 − 0.308538) / 0.866386 = 0.790931,
    b(2)/b(0) = (0.999767 − 0.691462) / 0.866386 = 0.355852.
    """
    codec = LineCodec(CodecConfig(stride=4, sigma=4.0, target="blob", blob_sigma=1.0))
    lines = np.full((1, 23, 2, 2), np.nan)
    # cell (5, 4) centre = input pixel 4·5 + 1.5 = 21.5, 4·4 + 1.5 = 17.5; the other end far away
    lines[0, 0] = [[21.5, 17.5], [61.5, 25.5]]
    heat = codec.encode(lines, (80, 40))["heatmaps"][0, 0].numpy()
    assert heat.shape == (10, 20)
    block = heat[3:6, 4:7]
    want = np.array(
        [[0.625572, 0.790931, 0.625572], [0.790931, 1.0, 0.790931], [0.625572, 0.790931, 0.625572]]
    )
    np.testing.assert_allclose(block, want, atol=1e-5)
    assert heat[4, 7] == pytest.approx(0.355852, abs=1e-5) and heat[4, 3] == pytest.approx(0.355852, abs=1e-5)
    outside = heat.copy()
    outside[3:6, 4:7] = 0
    outside[5:8, 14:17] = 0  # the second extremity's block (cell (15, 6))
    assert outside.max() < 0.36 < block.min()
    # the Gaussian target of the same codec is different (sigma 4 cells: wider)
    gauss = LineCodec(CodecConfig(stride=4, sigma=4.0)).encode(lines, (80, 40))["heatmaps"][0, 0].numpy()
    assert gauss[4, 5] == pytest.approx(1.0) and gauss[4, 7] == pytest.approx(np.exp(-4 / 32), abs=1e-6)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_blob_target_decodes_to_the_extremities_within_half_a_pixel(seed: int) -> None:
    """Arg-max + log-quadratic refinement on a blob: < 0.5 px (measured 0.03) away from the map's border cells;
    in a border cell the one-sided parabola (exact for Gaussians only) is within 1 px (measured 0.95)."""
    codec = LineCodec(CodecConfig(stride=4, sigma=4.0, target="blob"))
    rng = np.random.default_rng(seed)
    lines = _random_points(rng, (2, 23, 2))
    far = np.linalg.norm(lines[:, :, 0] - lines[:, :, 1], axis=-1) > 40
    lines[~far] = np.nan
    enc = codec.encode(lines, WH)
    assert torch.equal(enc["presence"].bool(), torch.from_numpy(far))
    ends = codec.decode(enc["heatmaps"])["endpoints"]
    swap = np.abs(ends - lines).max(axis=(-1, -2)) > np.abs(ends - lines[:, :, ::-1]).max(axis=(-1, -2))
    ends = np.where(swap[..., None, None], ends[:, :, ::-1], ends)
    err = np.abs(ends - lines).max(axis=-1)[far]  # (M, 2) per extremity
    cells = codec.to_cells(torch.from_numpy(lines[far])).numpy()
    size = np.array(codec.heatmap_wh(WH)) - 1
    border = (np.minimum(cells, size - cells) < 0.5).any(axis=-1)
    assert err[~border].max() < 0.5
    assert err.max() < 1.0


def test_codec_rejects_unknown_target() -> None:
    with pytest.raises(ValueError, match="target"):
        CodecConfig(target="box")


def test_keypoint_decode_reads_the_maps_in_place() -> None:
    """The decoder takes the keypoint channels as a view of the model's (N, K + 1, H, W) output, not a copy: the
    same peaks and values as on a contiguous copy of those channels."""
    rng = np.random.default_rng(2)
    maps = rng.random((3, NUM_KEYPOINTS + 1, 20, 30)).astype(np.float32)
    codec = KeypointCodec()
    got = codec.decode(maps)
    want = codec.decode(np.ascontiguousarray(maps[:, :NUM_KEYPOINTS]))
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
