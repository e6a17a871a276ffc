"""Plotting helpers for the book's chapters (kept out of the chapters so they stay readable).

One module per topic (``viz.world``, ``viz.slam``, …). Each function draws on a matplotlib axes or
figure it is given or creates, and returns it; nothing here is needed by the library itself.
"""
