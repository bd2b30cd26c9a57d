"""Features: the driving-safety field, graph attention, the spatial-temporal encoder."""
