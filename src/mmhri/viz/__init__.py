"""Plots and live views."""
