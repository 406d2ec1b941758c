"""Drawings: the side, front and top views (SVG, PNG copies) and the result plots."""
