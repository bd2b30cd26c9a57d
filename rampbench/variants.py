"""Named variants of a method: the paper's ablations and ours.

A variant changes the method's config, the environment's settings, or both.
"""

from __future__ import annotations

VARIANTS: dict[str, dict] = {
    "no-gat": {
        "method": {"use_gat": False},
        "env": {},
        "description": "MLP over the padded neighbour set instead of GAT (paper)",
    },
    "no-safety-field": {
        "method": {"use_safety_field": False},
        "env": {},
        "description": "without the safety-field features (paper)",
    },
    "no-lstm": {
        "method": {"use_lstm": False},
        "env": {},
        "description": "last decision step only (paper)",
    },
    "no-per": {
        "method": {"prioritized": False},
        "env": {},
        "description": "uniform replay (ours)",
    },
    "no-kalman": {
        "method": {},
        "env": {"sensing": "raw"},
        "description": "raw noisy, late V2V messages (ours)",
    },
    "no-v2v": {
        "method": {},
        "env": {"sensing": "onboard"},
        "description": "onboard sensing only, 60 m, no intentions (ours)",
    },
}
PAPER_ABLATIONS = ("no-gat", "no-safety-field", "no-lstm")


def resolve(variant: str | None) -> dict:
    """The config overrides of a variant name ('' or None: the full method)."""
    if not variant:
        return {"method": {}, "env": {}}
    if variant not in VARIANTS:
        raise KeyError(f"unknown variant {variant!r}; choose from {', '.join(VARIANTS)}")
    return VARIANTS[variant]
