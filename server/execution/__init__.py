"""Flying a planned mission: per-vehicle progress and the control-tick loop."""
