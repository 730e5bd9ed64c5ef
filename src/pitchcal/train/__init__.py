"""Training of the heatmap models (torch): data, losses and the loop behind ``pitchcal train``."""
