"""The Viser viewer (``tigrasp viewer``): a client of the REST API for annotators and reviewers.

One module per panel (login, browse, paint, review), with the pure parts apart: picking (ray-mesh
intersection), colormaps and legends, gripper glyphs, scene building from API data.
"""
