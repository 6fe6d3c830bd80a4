"""Onboard-style exploration flight stack: mapping, frontiers, policy, planning, control, mission.

This package is what runs on (or next to) the vehicle. It depends on numpy, scipy, numba,
filterpy and onnxruntime only; it never imports ``training``, ``sim_hil`` or
``firmware_bridge`` (see DESIGN.md), and the app layer loads bridges lazily by URI scheme.
"""

__version__ = "0.1.0"
