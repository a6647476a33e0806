"""The paper's published figures on its simulated mission, quoted as printed.

They are not all mutually consistent: compare shapes and orders of magnitude.
"""

PAPER = {
    "texture_consistency_pct": 93.33,                       # section V.A
    "texture_ranking": ["first-year", "multi-year", "platelet", "frazil"],  # Table I
    # Table I, simulated rows at 1600x900 ("Voronoi ice", 960x540, taken as multi-year)
    "texture_pct": {"first-year": 0.179, "multi-year": 48.038, "platelet": 48.647,
                    "frazil": 94.551},
    # Table IV: correct frame detection, %
    "frame_accuracy_by_ice_pct": {
        "points": {"first-year": 93.89, "multi-year": 95.83, "platelet": 57.21, "frazil": 100.0},
        "hue-peaks": {"first-year": 98.33, "multi-year": 100.0, "platelet": 80.18, "frazil": 0.0},
        "hue-threshold": {"first-year": 93.89, "multi-year": 100.0, "platelet": 81.53,
                          "frazil": 0.0},
    },
    "frame_accuracy_pct": {"hue-peaks": 88.5},                 # V.C, over 600 frames
    "frames_missed": {"hue-peaks": 27},                        # V.C
    "frames_with_false_detection": {"points": 6, "hue-peaks": 42},  # Fig. 10 text, V.C
    "anomalies": {                                             # Fig. 10, Fig. 14
        "points": {"detected": 18, "total": 24},
        "hue-peaks": {"detected": 20, "total": 20},
        "hue-threshold": {"detected": 20, "total": 20},
    },
    "false_detections": {"points": 6, "hue-peaks": 1, "hue-threshold": 10},  # Fig. 10, 14
    "colour_within_1pp_pct": 95.0,                              # V.D
}
