"""Traffic on the road: the IDM/MOBIL vehicles at a density kept in a window around the
ego (:mod:`.flow`), the compiled core that drives them (:mod:`.kernels`, the numba ports;
:mod:`.compiled`, their Python side), and the counterfactual copy without the ego
(:mod:`.counterfactual`)."""
