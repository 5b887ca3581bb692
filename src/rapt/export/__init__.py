"""Export a checkpoint to a self-contained ONNX graph (no torch needed)."""

from rapt.export.onnx_graph import export_onnx, read_contract

__all__ = ["export_onnx", "read_contract"]
