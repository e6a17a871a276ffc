"""Experiments on trained agents: evaluation (:mod:`.evaluate`) and, later, the robustness study."""
