"""Speed sweeps: each gait's feasible speed range and why it ends there (paper Fig. 8).

:func:`sweep_speeds` solves a gait over a list of speeds by *continuation*: the list
is cut into contiguous segments of at most ``chain_length`` speeds; each segment is one
work unit that solves its middle speed cold (the best of ``seed_starts`` built-in
starts, by default all sixteen), then walks up and down
from it, warm-starting every speed from its neighbour's optimum (warm solves use the
lifted dynamics, :func:`solve_gait`). A speed that fails from its neighbour is retried
from the built-in guess before it is declared infeasible. Then every speed is solved
again warm from each optimal neighbour, in rounds of parallel walks, until no speed is
improved so by more than 0.1 % (relaxation to a fixed point; ``relax=False`` skips it).
Then every boundary between a feasible and an infeasible speed is bisected to
``resolution`` (one work unit per boundary), and the relaxation goes on with the bisected
speeds among the list's, bisecting the boundaries that move, until neither changes
anything: the fixed point is over every speed solved. The decomposition depends on the speed
list only, so the result is the same whatever ``executor`` runs the units, to the last
bit (the built-in guess's wrenches are rounded, ``refine.WRENCH_DIGITS``: a cold start's
IPOPT path changes with their last bits). A local pool (``jobs``) runs the bisections
before the chains still waiting.

With ``out=``, every finished point is appended to that CSV file as soon as it is
solved (and its solution saved beside it, in ``<out>.solutions/``); re-running with
the same ``out`` skips the speeds already there and warm-starts from their solutions.

The modules: :mod:`~bipedopt.optimize.sweep.result` (:class:`SweepResult`,
:class:`SweepPoint` and its :class:`Origin`, CSV/JSON), :mod:`~bipedopt.optimize.sweep.store`
(the ``out`` file and its solutions), :mod:`~bipedopt.optimize.sweep.continuation` (the
strategy and its work units), :mod:`~bipedopt.optimize.sweep.relax` (the relaxation),
:mod:`~bipedopt.optimize.sweep.executor` (running the units); the Fig. 8 plot is drawn by
:mod:`bipedopt.viz.sweep_plots`.
"""

# the private names: for the tests, which reach them through the package
from bipedopt.optimize.sweep.continuation import (
    _bisection_units,  # noqa: F401
    _default_solver,  # noqa: F401
    _run_bisection,  # noqa: F401
    solve_gait,
    sweep_gaits,
    sweep_speeds,
)
from bipedopt.optimize.sweep.executor import (
    SweepWorkerError,
    _PriorityPool,  # noqa: F401
    _unit_priority,  # noqa: F401
)
from bipedopt.optimize.sweep.result import (
    COLUMNS,
    LIMIT_FAMILIES,
    Origin,
    SweepPoint,
    SweepResult,
    SweepStoreError,
    plot_sweeps,
)

__all__ = [
    "COLUMNS", "LIMIT_FAMILIES", "Origin", "SweepPoint", "SweepResult", "SweepStoreError",
    "SweepWorkerError",
    "plot_sweeps", "solve_gait", "sweep_gaits", "sweep_speeds",
]
