"""Matplotlib figures and animations (Agg, no pyplot state)."""
