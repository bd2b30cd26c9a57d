"""The ego vehicle: a highway-env vehicle steered and throttled by the shared PID loops
(:mod:`.ego`)."""
