"""Figures and the report that set results beside the thesis's."""
