"""Exporting policies out of Python: C99 sources (:mod:`.c_source`, any classical or learned policy), plain weights
(:mod:`.weights`, learned agents; loaded back without torch), ONNX (:mod:`.onnx_graph`, learned agents); building
and flying the C (:mod:`.build`), checking it in closed loop (:mod:`.parity`) and sizing it for a Cortex-M4F
(:mod:`.mcu`). See docs/export.md."""

FORMATS = ("c", "onnx", "npz")
"""What ``scripts/export.py --format`` writes."""
