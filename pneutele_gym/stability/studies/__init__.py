"""Studies built on the evaluator: the paper's continuous-time loop (eq. 31, ``paper_loop``), its Table 2 and
Appendix A (``paper``), the integrator's substep convergence study (``convergence``) and stability maps over
parameters (``sweep``)."""
