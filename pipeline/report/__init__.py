"""Figures for reports; `pipeline.report.gallery.condition_gallery` draws the condition grid.

Submodules import the simulators they need, so importing this package stays cheap.
"""
