"""``icemap analyze-frame IMAGE``: the four paper algorithms on one image, printed as JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import click

from icemap.cli.options import setup_logging, verbosity_options


@click.command("analyze-frame")
@click.argument("image", type=click.Path(path_type=Path))
@click.option("--config", "config_path", type=click.Path(path_type=Path),
              help="TOML file of parameters (see docs/configuration.md).")
@click.option("--mask", "mask_path", type=click.Path(path_type=Path),
              help="PNG of the image's size: white = analysed, black = ignored (vehicle, tether).")
@click.option("--indent", type=int, default=2, show_default=True, help="JSON indentation.")
@verbosity_options(quiet=False)  # it prints JSON only: no bar or summary to silence
@click.pass_context
def analyze_frame(ctx, image, config_path, mask_path, indent, verbose):
    """Run texture, point-anomaly, colour and hue-anomaly detection on IMAGE; print JSON.

    Example: icemap analyze-frame frame.png --mask vehicle_mask.png
    """
    setup_logging(ctx, verbose, False)
    from icemap.config import load_config
    from icemap.core.frame import analyze_frame as run
    from icemap.io.images import read_image
    from icemap.io.masks import load_mask

    config = load_config(config_path)
    frame = read_image(image)
    mask = load_mask(mask_path, frame.shape[:2]) if mask_path else None
    result = run(frame, mask=mask, config=config)
    height, width = frame.shape[:2]
    out = dict(
        image=str(image), width=width, height=height, **result.as_record(),
        detections={method: [_finite(d.as_record()) for d in found]
                    for method, found in result.detections.items()},
    )
    click.echo(json.dumps(_finite(out), indent=indent or None))


def _finite(record: dict) -> dict:
    """JSON has no NaN: undefined values (spread without SURF points) become null."""
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in record.items()}
