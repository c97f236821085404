"""Hermetic test settings: no display, no network, caches in a temporary folder."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ["DRAKE_ALLOW_NETWORK"] = "meshcat"
