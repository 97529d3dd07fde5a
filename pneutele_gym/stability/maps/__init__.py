"""Spectra of iterated maps ``x -> F(x)``: the front door ``lyapunov_spectrum_map`` (``iterated_map``)."""
