"""``evaluation.md``: the evaluation's figures beside the paper's."""

from __future__ import annotations

from icemap.evaluate.paper import PAPER
from icemap.evaluate.truth import ICE_TYPES


def _f(value, suffix=" %") -> str:
    return "n/a" if value is None else f"{value:.2f}{suffix}"


def _paper(value, suffix=" %") -> str:
    return "-" if value is None else f"{value:g}{suffix}"


def evaluation_markdown(result: dict) -> str:
    """The evaluation as a Markdown page (the paper's figures beside simulator scores only)."""
    if result["truth"]["kind"] != "sim":
        return annotation_markdown(result)
    lines = ["# icemap evaluation", ""]
    fr = result["frames"]
    truth = result["truth"]
    lines += [
        f"- run: `{result.get('run', {}).get('path', '')}`",
        f"- truth: `{truth['path']}` ({'simulator' if truth['kind'] == 'sim' else 'annotations'}"
        f", {truth['anomalies']} anomalies: "
        + ", ".join(f"{n} {c}" for c, n in truth["anomalies_by_class"].items()) + ")",
        f"- frames evaluated: {fr['evaluated']} of {fr['frame_size'][0]}x{fr['frame_size'][1]}"
        + (f" ({fr['straddling']} straddle two ice types)" if fr.get("straddling") is not None
           else ""),
        "- rules (docs/evaluation.md): visible when >= "
        f"{result['rules']['min_visible_fraction']} of the frame; a detection matches when its "
        f"box meets the visible pixels grown by {result['rules']['grow_px']} px; hue methods "
        "are scored on non-blue anomalies, the others on all.",
        "",
        "The paper's figures are quoted as published; they are not all consistent with each "
        "other, so compare shapes and orders of magnitude.",
        "",
    ]
    tex = result.get("texture")
    if tex and tex.get("frames"):
        lines += ["## Texture (Table I)", "",
                  "| ice type | frames | median point cover, % | paper (Table I), % | "
                  "median SURF points | median GFTT points |",
                  "|---|---:|---:|---:|---:|---:|"]
        for t, row in tex["per_type"].items():
            lines.append(f"| {t} | {row['frames']} | {row['median_texture_pct']:.3f} | "
                         f"{_paper(PAPER['texture_pct'].get(t), '')} | "
                         f"{_num(row.get('median_n_surf'))} | {_num(row.get('median_n_gftt'))} |")
        lines += ["",
                  f"- texture consistency (frames nearest their own type's median): "
                  f"**{_f(tex['consistency_pct'])}** (paper {PAPER['texture_consistency_pct']} %)"
                  + (f"; {_f(tex.get('consistency_pct_not_straddling'))} without straddling "
                     "frames" if "consistency_pct_not_straddling" in tex else ""),
                  f"- ranking by median: {' < '.join(tex['ranking'])} "
                  f"({'as' if tex['ranking_as_paper'] else 'NOT as'} the paper: "
                  f"{' < '.join(PAPER['texture_ranking'])})", ""]
    methods = result["methods"]
    names = list(methods)
    if any(methods[m]["frame_accuracy_by_ice_pct"] for m in names):
        lines += ["## Frame detection accuracy (Table IV)", "",
                  "A frame is correct when 'any detection' equals 'a truth anomaly visible'.", "",
                  "| ice type | " + " | ".join(f"{m} | paper" for m in names) + " |",
                  "|---|" + "---:|---:|" * len(names)]
        rows = [t for t in ICE_TYPES if any(t in methods[m]["frame_accuracy_by_ice_pct"]
                                            for m in names)]
        for t in rows + ["straddling", "not straddling"]:
            cells = []
            for m in names:
                by = methods[m]["frame_accuracy_by_ice_pct"].get(t)
                cells.append(_f(by["pct"]) + f" ({by['frames']})" if by else "n/a")
                cells.append(_paper(PAPER["frame_accuracy_by_ice_pct"].get(m, {}).get(t)))
            lines.append(f"| {t} | " + " | ".join(cells) + " |")
        cells = []
        for m in names:
            cells += [_f(methods[m]["frame_accuracy_pct"]),
                      _paper(PAPER["frame_accuracy_pct"].get(m))]
        lines += ["| **whole mission** | " + " | ".join(cells) + " |", ""]
    else:
        lines += ["## Frame detection accuracy", "", "| method | correct frames |", "|---|---:|"]
        for m in names:
            lines.append(f"| {m} | {_f(methods[m]['frame_accuracy_pct'])} |")
        lines.append("")
    lines += ["## Anomalies and false detections (Fig. 10, Fig. 14)", "",
              "| method | scored on | anomalies detected | paper | false detections | paper | "
              "frames with a false detection | frames with a miss | precision | "
              "anomaly-frame recall |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in names:
        s = methods[m]
        pa = PAPER["anomalies"].get(m)
        paper_found = f"{pa['detected']} / {pa['total']}" if pa else "-"
        lines.append(
            f"| {m} | {', '.join(s['scored_on'])} | {s['anomalies']['detected']} / "
            f"{s['anomalies']['total']} | {paper_found} | "
            f"{s['detections']['false']} | {_paper(PAPER['false_detections'].get(m), '')} | "
            f"{s['frames']['with_false_detection']} | {s['frames']['missed']} | "
            f"{_f(s['detections']['precision_pct'])} | {_f(s['anomaly_frames']['recall_pct'])} |")
    lines.append("")
    for m in names:
        missed = methods[m]["anomalies"]["missed_ids"]
        if missed:
            lines.append(f"- {m} missed anomalies: {', '.join(str(i) for i in missed)}")
    lines.append("")
    lines += matches_markdown(result.get("matches"))
    col = result.get("colour")
    if col and col.get("frames"):
        lines += ["## Colour estimate (section V.D)", "",
                  f"- frames whose `nonice_pct` is within {col['tolerance_pp']} pp of the true "
                  f"non-ice share: **{_f(col['within_pct'])}** (paper "
                  f"{PAPER['colour_within_1pp_pct']} %)",
                  f"- mean absolute error {col['mean_abs_error_pp']:.3f} pp, largest "
                  f"{col['max_abs_error_pp']:.3f} pp", ""]
    return "\n".join(lines)


MATCHES_HEADING = "## Truth anomalies and the icemap anomalies that found them"


def matches_markdown(matches) -> list[str]:
    """The table of truth id -> icemap anomaly id, method and first detected frame."""
    if not matches:
        return []
    lines = [MATCHES_HEADING, "",
             "One row per truth anomaly and icemap anomaly (`anomalies.csv` id) whose detections "
             "by a method matched it; '-' = no method found it.", "",
             "| truth id | kind | class | method | icemap anomaly | first detected frame | "
             "frames | detections |",
             "|---:|---|---|---|---:|---:|---:|---:|"]
    for r in matches:
        def cell(v):
            return "-" if v is None else str(v).replace("|", "\\|")
        lines.append(f"| {r['truth_id']} | {cell(r.get('kind'))} | {cell(r.get('color_class'))} "
                     f"| {cell(r['method'])} | {cell(r['anomaly_id'])} | "
                     f"{cell(r['first_frame'])} | {r['frames']} | {r['detections']} |")
    return lines + [""]


def _num(v) -> str:
    return "n/a" if v is None else f"{v:.0f}"


def annotation_markdown(result: dict) -> str:
    """The evaluation against box annotations: precision and recall per method and class."""
    truth, fr, rules = result["truth"], result["frames"], result["rules"]
    lines = ["# icemap evaluation", "",
             f"- run: `{result.get('run', {}).get('path', '')}`",
             f"- truth: `{truth['path']}` ({truth['kind']} annotations: {truth['boxes']} boxes "
             f"of {truth['anomalies']} objects on the scored frames)",
             f"- frames scored: {fr['evaluated']} annotated frames of the run "
             f"({fr['frame_size'][0]}x{fr['frame_size'][1]})"
             + (f"; {truth['unmatched_frames']} annotated frames are not frames of the run"
                if truth.get("unmatched_frames") else "")
             + ("; unlisted frames count as empty (--exhaustive)" if truth.get("exhaustive")
                else ""),
             f"- rules (docs/evaluation.md): a detection is a hit when its IoU with a truth box "
             f"is >= {rules['min_iou']}, one detection per box (a second one is false); only "
             f"annotated frames are scored; hue methods are scored on non-blue classes, the "
             f"others on all."]
    if truth.get("rescaled_from"):
        lines.append(f"- boxes drawn on {', '.join(truth['rescaled_from'])} images were "
                     f"rescaled to the run's frame size")
    lines += ["", "The paper's figures are for its simulated mission and are not shown beside "
              "scores on annotations.", "",
              "## Precision and recall", "",
              "| method | scored on | detections | true | false | precision | truth boxes | "
              "found | recall | objects found | frames with a false detection |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m, s in result["methods"].items():
        d, b, a = s["detections"], s["boxes"], s["anomalies"]
        lines.append(f"| {m} | {', '.join(s['scored_on'])} | {d['total']} | {d['true']} | "
                     f"{d['false']} | {_f(d['precision_pct'])} | {b['truth']} | {b['found']} | "
                     f"{_f(b['recall_pct'])} | {a['detected']} / {a['total']} | "
                     f"{s['frames']['with_false_detection']} |")
    lines.append("")
    classes = sorted({c for s in result["methods"].values() for c in s.get("per_class", {})})
    if classes:
        names = list(result["methods"])
        lines += ["## Recall per class", "",
                  "| class | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for c in classes:
            cells = []
            for m in names:
                pc = result["methods"][m].get("per_class", {}).get(c)
                cells.append("-" if pc is None else
                             f"{pc['found']} / {pc['boxes']} ({_f(pc['recall_pct'])})")
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += matches_markdown(result.get("matches"))
    return "\n".join(lines)
