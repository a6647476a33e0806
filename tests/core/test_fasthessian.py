"""Tests of the SURF (fast-Hessian) detector on tiny synthetic images with known answers."""

from fractions import Fraction

import numpy as np
import pytest
from scipy import signal

from icemap.core.fasthessian import fast_hessian, hessian_layer, layer_sizes
from icemap.errors import ConfigError, InputError

# surf.cpp's 9x9 patterns, written out again here so that the reference below does not share
# the module's tables: (x1, y1, x2, y2, weight) of half-open boxes.
DXX = ((0, 2, 3, 7, 1), (3, 2, 6, 7, -2), (6, 2, 9, 7, 1))
DYY = ((2, 0, 7, 3, 1), (2, 3, 7, 6, -2), (2, 6, 7, 9, 1))
DXY = ((1, 1, 4, 4, 1), (5, 1, 8, 4, -1), (1, 5, 4, 8, -1), (5, 5, 8, 8, 1))


def blob_image(shape, centre, sigma, amplitude, background=100):
    """uint8 image of one Gaussian blob (``amplitude`` < 0: dark) on a flat background."""
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    r2 = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2
    image = background + amplitude * np.exp(-r2 / (2 * sigma**2))
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def nearest(kps, xy):
    """Index of the keypoint nearest ``xy`` and its distance (inf when there is none)."""
    if len(kps) == 0:
        return -1, np.inf
    d = np.hypot(kps.xy[:, 0] - xy[0], kps.xy[:, 1] - xy[1])
    return int(np.argmin(d)), float(d.min())


def reference_det(image, size, step):
    """det(H) of one layer by direct correlation with the box kernels: no integral image.

    Laid out as surf.cpp's det matrix: the filter with top-left pixel (i*step, j*step) goes to
    [i + m, j + m] with m = (size // 2) // step; the rest is 0.
    """
    def kernel(pattern):
        k = np.zeros((size, size))
        for x1, y1, x2, y2, weight in pattern:
            # Exact rational scaling; surf.cpp's float ratio never lands on a .5 tie.
            x1, y1, x2, y2 = (round(Fraction(v * size, 9)) for v in (x1, y1, x2, y2))
            k[y1:y2, x1:x2] += weight / ((x2 - x1) * (y2 - y1))
        return k

    img = image.astype(np.float64)
    dxx, dyy, dxy = (signal.correlate(img, kernel(p), mode="valid") for p in (DXX, DYY, DXY))
    full = (dxx * dyy - 0.81 * dxy**2)[::step, ::step]
    out = np.zeros((image.shape[0] // step, image.shape[1] // step))
    m = (size // 2) // step
    out[m:m + full.shape[0], m:m + full.shape[1]] = full
    return out


# --------------------------------------------------------------------------- box filters
def test_det_of_a_small_square_by_hand():
    # A 3x3 square of 255 centred in the 9x9 filter: it fills 9 of the 15 pixels of the -2
    # lobes of Dxx and Dyy (mean 153) and one corner pixel of each Dxy box, which cancel:
    # Dxx = Dyy = -2 * 153 = -306, Dxy = 0, det = 306^2.
    image = np.zeros((20, 20), np.uint8)
    image[8:11, 8:11] = 255
    det = hessian_layer(image, size=9)
    assert det[9, 9] == pytest.approx(306.0**2, rel=1e-6)
    assert np.unravel_index(np.argmax(det), det.shape) == (9, 9)


@pytest.mark.parametrize("octave", [0, 1])
def test_kernel_matches_direct_correlation(octave):
    rng = np.random.default_rng(7)
    image = rng.integers(0, 256, (61, 74), dtype=np.uint8)
    step = 1 << octave
    for size in layer_sizes(2, 3)[octave]:
        if size > min(image.shape):
            continue
        ref = reference_det(image, int(size), step)
        got = hessian_layer(image, size=int(size), step=step)
        assert got.shape == ref.shape
        # float32 box responses of up to ~500 grey levels: det good to well under 1.
        np.testing.assert_allclose(got, ref, rtol=1e-5, atol=0.5)


def test_layer_sizes_follow_opencv():
    assert layer_sizes(4, 3).tolist() == [[9, 15, 21, 27, 33], [18, 30, 42, 54, 66],
                                          [36, 60, 84, 108, 132], [72, 120, 168, 216, 264]]


# --------------------------------------------------------------------------- detection
@pytest.mark.parametrize("amplitude", [120, -90], ids=["bright", "dark"])
def test_blobs_are_found_at_their_centre_with_growing_size(amplitude):
    centre = (96, 94)
    sizes = []
    for sigma in (3, 4, 8, 12):
        kps = fast_hessian(blob_image((192, 192), centre, sigma, amplitude))
        assert len(kps) >= 1
        # The strongest keypoint is the blob, at its centre.
        assert np.hypot(*(kps.xy[0] - centre)) < 1.0
        sizes.append(float(kps.size[0]))
    # Box filters of side ~5.5 sigma respond best to a Gaussian of that sigma.
    assert sizes == sorted(sizes) and len(set(sizes)) == len(sizes)
    assert all(4.5 < size / sigma < 7.5 for size, sigma in zip(sizes, (3, 4, 8, 12)))


def test_symmetric_blob_in_the_first_octave_is_located_exactly():
    # A blob centred on a pixel of the first octave's sampling grid has a symmetric
    # neighbourhood: the interpolation moves it in scale only.
    kps = fast_hessian(blob_image((96, 96), (47, 45), 3, 120), n_octaves=1)
    assert len(kps) == 1
    assert kps.xy[0].tolist() == [47.0, 45.0]
    assert kps.xy.dtype == kps.size.dtype == kps.response.dtype == np.float32


@pytest.mark.parametrize("level", [0, 90, 255])
def test_flat_image_gives_no_keypoints(level):
    image = np.full((80, 120), level, np.uint8)
    assert len(fast_hessian(image, hessian_threshold=0.0)) == 0


def test_image_smaller_than_the_filters_gives_no_keypoints():
    assert len(fast_hessian(np.zeros((20, 20), np.uint8))) == 0
    assert len(fast_hessian(np.full((5, 400), 7, np.uint8))) == 0


def two_blobs(shape=(192, 224), offset=(0, 0)):
    """Two small bright blobs and a large dark one, moved by ``offset`` (x, y) pixels."""
    image = np.full(shape, 100.0)
    yy, xx = np.mgrid[:shape[0], :shape[1]]
    for (x, y), sigma, amplitude in (((70, 80), 3.0, 110), ((170, 50), 4.0, 90),
                                      ((140, 120), 7.0, -80)):
        r2 = (xx - x - offset[0]) ** 2 + (yy - y - offset[1]) ** 2
        image += amplitude * np.exp(-r2 / (2 * sigma**2))
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("shift", "n_octaves"), [((8, 16), 4), ((3, 5), 1)])
def test_shifting_the_image_shifts_the_keypoints(shift, n_octaves):
    # Octave o samples every 2**o pixels, so the shift keeps every octave's grid in place.
    before = fast_hessian(two_blobs(), n_octaves=n_octaves, hessian_threshold=50.0)
    after = fast_hessian(two_blobs(offset=shift), n_octaves=n_octaves, hessian_threshold=50.0)
    assert len(before) >= 2 and len(after) == len(before)
    np.testing.assert_allclose(after.xy, before.xy + np.float32(shift), rtol=0, atol=1e-4)
    np.testing.assert_array_equal(after.size, before.size)
    np.testing.assert_array_equal(after.response, before.response)


def test_keypoints_are_ordered_by_response():
    kps = fast_hessian(two_blobs(), hessian_threshold=0.0)
    assert len(kps) > 2
    assert np.all(np.diff(kps.response) <= 0)
    again = fast_hessian(two_blobs(), hessian_threshold=0.0)
    np.testing.assert_array_equal(kps.xy, again.xy)


def test_threshold_is_a_strict_bound_on_the_response():
    centre = (47, 45)
    image = blob_image((96, 96), centre, 3, 60)
    kps = fast_hessian(image, n_octaves=1, hessian_threshold=0.0)
    i, dist = nearest(kps, centre)
    assert dist < 0.5
    response = float(kps.response[i])
    # The response is det(H) of one middle layer (15, 21 or 27) at the centre sample.
    candidates = [reference_det(image, size, 1)[centre[1], centre[0]] for size in (15, 21, 27)]
    assert min(abs(c - response) for c in candidates) < 1e-3 * response

    assert nearest(fast_hessian(image, n_octaves=1, hessian_threshold=0.999 * response),
                   centre)[1] < 0.5
    assert nearest(fast_hessian(image, n_octaves=1, hessian_threshold=response),
                   centre)[1] == np.inf


# --------------------------------------------------------------------------- mask
def test_vehicle_behind_the_mask_creates_no_keypoints():
    rng = np.random.default_rng(3)
    ice = np.clip(np.rint(120 + rng.normal(0, 2, (128, 160))), 0, 255).astype(np.uint8)
    image = ice.copy()
    image[40:90, 100:] = 30    # a dark vehicle part entering from the right
    valid = np.ones(image.shape, np.uint8)
    valid[40:90, 100:] = 0

    assert len(fast_hessian(ice)) == 0            # mild noise alone stays below threshold
    assert len(fast_hessian(image)) > 0           # the vehicle's corners respond
    assert len(fast_hessian(image, mask=valid)) == 0
    assert len(fast_hessian(ice, mask=valid)) == 0


def test_blob_touching_the_mask_is_dropped_and_kept_away_from_it():
    centre = (60, 64)
    image = blob_image((128, 160), centre, 3, 120)
    kps = fast_hessian(image)
    i, _ = nearest(kps, centre)
    size = int(kps.size[i])

    touching = np.ones(image.shape, np.uint8)
    touching[:, centre[0] + (size - 1) // 2:] = 0      # inside the keypoint's square
    away = np.ones(image.shape, np.uint8)
    away[:, centre[0] + 2 * size:] = 0

    assert nearest(fast_hessian(image, mask=touching), centre)[1] == np.inf
    kept = fast_hessian(image, mask=away)
    j, dist = nearest(kept, centre)
    assert dist < 0.5 and kept.response[j] == kps.response[i]


def test_one_invalid_pixel_in_the_support_drops_the_keypoint():
    centre = (60, 64)
    image = blob_image((128, 160), centre, 3, 120)
    valid = np.ones(image.shape, np.uint8)
    valid[centre[1] + 2, centre[0] - 3] = 0
    assert nearest(fast_hessian(image, mask=valid), centre)[1] == np.inf
    valid = np.full(image.shape, 255, np.uint8)    # any non-zero value is valid
    assert nearest(fast_hessian(image, mask=valid), centre)[1] < 0.5


# --------------------------------------------------------------------------- input
@pytest.mark.parametrize("image", [
    np.zeros((40, 40), np.float32),
    np.zeros((40, 40, 3), np.uint8),
    np.zeros((0, 40), np.uint8),
    [[0, 1], [2, 3]],
], ids=["float", "3-channel", "empty", "list"])
def test_bad_image_raises_input_error(image):
    with pytest.raises(InputError):
        fast_hessian(image)


def test_mask_of_another_size_raises_input_error():
    with pytest.raises(InputError, match="mask"):
        fast_hessian(np.zeros((40, 50), np.uint8), mask=np.ones((50, 40), np.uint8))


@pytest.mark.parametrize("kwargs", [{"hessian_threshold": -1.0}, {"n_octaves": 0},
                                    {"n_octave_layers": 0}, {"n_octaves": 1.5}])
def test_bad_parameters_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        fast_hessian(np.zeros((40, 40), np.uint8), **kwargs)
