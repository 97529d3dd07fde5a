"""Spectra of flows ``dx/dt = f(x)``: the front door ``lyapunov_spectrum`` (``flow``), its compiled and
Python chunk kernels (``flow_kernel``, ``flow_numpy``), the exact tail on a fixed point (``fixed_point``) and
test systems with known spectra (``systems``)."""
