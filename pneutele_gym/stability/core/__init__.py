"""The evaluator's ground floor: the spectrum engine and what every run shares.

``engine`` (the one loop: transient, chunks, looks, stop), ``options`` (a run's validated options),
``accumulator`` (chunks in, exponents, intervals and the result out), ``estimators`` (offset-free rates and
their standard errors), ``verdict`` (verdicts, stop reasons, the decision rule), ``record`` (the result
record), ``neutral`` (the neutral directions of a marginal result), ``checks`` (argument checks),
``frames`` (tangent frames and QR), ``jacobians`` (finite-difference Jacobians and compiled QR),
``backend`` (compiled or Python right-hand sides), ``errors`` (``NonFiniteError``).
Nothing here imports the drivers above it.
"""
