"""Plotting helpers for the book's chapters (the uninteresting plotting code lives here)."""
