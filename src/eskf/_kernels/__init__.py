"""The compiled kernels (numba), private: the engine's inner loops, imported lazily.

Nothing here is imported by ``import eskf``; :mod:`eskf.propagator`, :mod:`eskf.batch` and
:mod:`eskf.filter` import these modules on the first compiled call.

- :mod:`.propagation` — one propagation step and the whole-interval loops (``_run_local``: the
  closed-form local kernel; ``_run_generic``: the ECEF / series kernel);
- :mod:`.prep` — the interpolation nodes of a call (sample models, duplicates, extrapolation);
- :mod:`.call` — one compiled call per ``Propagator.propagate`` (preparation, kernel, covariance
  write-back, health check);
- :mod:`.batch` — many filters at once, without the GIL (``eskf.propagate_batch``);
- :mod:`.filter` — the ``Filter``'s camera frame (propagation + clone + marginalisation) and its
  stacked update (``update_call``).

The text I/O kernels live with the readers (:mod:`eskf.io._fastio`); the compile notice and the
two-process first-run compile are :mod:`eskf._jit_notice` and :mod:`eskf._warmup`.
"""
