"""Renders: stick-figure videos of clips (matplotlib, Agg)."""
