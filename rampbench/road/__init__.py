"""The road: the two ramps' lane networks and layouts (:mod:`.geometry`) on a highway-env
road with cheap lane lookup, neighbour search and collision checks (:mod:`.fast_road`)."""
