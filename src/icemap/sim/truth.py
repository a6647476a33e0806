"""Ground truth of one simulated frame, read off the label layers the frame was rendered with.

Visible pixels of an anomaly are stored exactly and compactly as a run-length code inside their
box (see :func:`rle_encode`); ``icemap.evaluate`` decodes them with :func:`rle_decode`.
"""

from __future__ import annotations

import numpy as np

from icemap.sim.mission import ICE_TYPES


def rle_encode(mask: np.ndarray) -> list[int]:
    """Run lengths of a 2-D boolean mask read row by row, starting with a run of False.

    Examples
    --------
    >>> rle_encode(np.array([[0, 1, 1], [1, 0, 0]], bool))
    [1, 3, 2]
    """
    flat = np.asarray(mask, bool).ravel()
    if flat.size == 0:
        return []
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    runs = np.diff(np.concatenate(([0], change, [flat.size])))
    if flat[0]:
        runs = np.concatenate(([0], runs))
    return [int(r) for r in runs]


def rle_decode(runs, shape: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`rle_encode`: the (h, w) boolean mask.

    Examples
    --------
    >>> rle_decode([1, 3, 2], (2, 3)).astype(int).tolist()
    [[0, 1, 1], [1, 0, 0]]
    """
    runs = np.asarray(runs, np.int64)
    total = int(shape[0]) * int(shape[1])
    if runs.sum() != total:
        raise ValueError(f"run lengths add up to {int(runs.sum())}, not to the box's {total} px")
    values = np.arange(len(runs)) % 2 == 1
    return np.repeat(values, runs).reshape(shape)


def frame_truth(ice: np.ndarray, ids: np.ndarray, *, anomalies: dict[int, dict],
                px_area_m2: float, world_cell_m2: float, valid: np.ndarray | None = None
                ) -> dict:
    """Ice shares, non-ice fraction and the visible anomalies of one frame.

    Parameters
    ----------
    ice, ids : (H, W) uint8
        Ice type and anomaly id of every pixel (:meth:`icemap.sim.render.Camera.labels`).
    anomalies : dict
        Anomaly records by id (``color_class``, ``world_px``).
    px_area_m2, world_cell_m2 : float
        Area of one frame pixel on the ice and of one world raster cell, for visible fractions.
    valid : (H, W) bool, optional
        Pixels not hidden by the vehicle.
    """
    n_valid = ids.size if valid is None else int(np.count_nonzero(valid))
    ice_v = ice if valid is None else ice[valid]
    shares = np.bincount(ice_v.ravel(), minlength=len(ICE_TYPES)) / max(n_valid, 1)
    counts = np.bincount(ids.ravel(), minlength=256)  # vehicle pixels already carry id 0
    visible = []
    nonice_px = 0
    for aid in np.flatnonzero(counts[1:]) + 1:
        aid = int(aid)
        mask = ids == aid
        x, y, w, h = _bounding_rect(mask)
        box_mask = mask[y:y + h, x:x + w]
        n = int(counts[aid])
        record = anomalies[aid]
        full_px = record["world_px"] * world_cell_m2 / px_area_m2
        visible.append(dict(id=aid, visible_px=n, visible_fraction=round(min(n / full_px, 1.0), 5),
                            box=[x, y, x + w, y + h], rle=rle_encode(box_mask)))
        if record["color_class"] == "non-blue":
            nonice_px += n
    majority = int(np.argmax(shares))
    return dict(
        ice_type=ICE_TYPES[majority],
        ice_fractions={t: round(float(s), 5) for t, s in zip(ICE_TYPES, shares)},
        valid_px=n_valid,
        nonice_fraction=round(nonice_px / max(n_valid, 1), 7),
        nonice_px=nonice_px,
        anomalies=visible,
    )


def _bounding_rect(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    return int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)
