"""The sampled closed loop under a policy: the front door ``closed_loop_spectrum`` (``closed_loop``), the
compiled loop kernels (``loop_kernel``) and their tangent runner (``sampled_loop``), the renormalised twin
``twin_divergence`` (``twin``) and the substep-resolution check of both (``resolution``)."""
