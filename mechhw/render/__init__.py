"""Matplotlib figures and animations, drawn off-screen (Agg, no pyplot state) into bytes.

``figure``: Agg figures and PNG bytes; ``trace``: an assembly and its marker paths;
``animation``: a GIF of one cycle; ``synthesis``: target against candidate curves;
``drive``: a drive run and a bench report.
"""
