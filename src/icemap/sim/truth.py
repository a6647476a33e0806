"""Ground truth of one simulated frame, read off the label layers the frame was rendered with.

The format is :mod:`icemap.evaluate.truth`'s: visible pixels of an anomaly and the regions a
detector must not flag are stored exactly as a run-length code inside their box
(:func:`~icemap.evaluate.truth.rle_encode`).
"""

from __future__ import annotations

import numpy as np

from icemap.evaluate.truth import PAPER_ICE_TYPES, do_not_flag_regions, rle_encode


def frame_truth(ice: np.ndarray, ids: np.ndarray, *, anomalies: dict[int, dict],
                px_area_m2: float, world_cell_m2: float, valid: np.ndarray | None = None,
                ice_types: tuple[str, ...] = PAPER_ICE_TYPES, algae: np.ndarray | None = None,
                do_not_flag: dict[str, np.ndarray] | None = None) -> dict:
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
    ice_types : tuple of str
        The ice types the world has (the label values index
        :data:`icemap.evaluate.truth.ICE_TYPES`).
    algae : (H, W) bool, optional
        Background covered by ice algae (not anomalies): ``algae_coverage`` is its share of the
        valid pixels.
    do_not_flag : dict of cause -> (H, W) bool, optional
        Regions of this frame a detector must not flag (static ones are written once).
    """
    n_valid = ids.size if valid is None else int(np.count_nonzero(valid))
    ice_v = ice if valid is None else ice[valid]
    shares = np.bincount(ice_v.ravel(), minlength=len(ice_types)) / max(n_valid, 1)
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
    algae_px = 0
    if algae is not None:
        algae_px = int(np.count_nonzero(algae if valid is None else algae & valid))
    return dict(
        ice_type=ice_types[majority],
        ice_fractions={t: round(float(s), 5) for t, s in zip(ice_types, shares)},
        valid_px=n_valid,
        nonice_fraction=round(nonice_px / max(n_valid, 1), 7),
        nonice_px=nonice_px,
        algae_coverage=round(algae_px / max(n_valid, 1), 7),
        anomalies=visible,
        do_not_flag=do_not_flag_regions(do_not_flag),
    )


def _bounding_rect(mask: np.ndarray) -> tuple[int, int, int, int]:
    rows = np.flatnonzero(mask.any(1))
    cols = np.flatnonzero(mask.any(0))
    return int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)
