"""A frozen copy of the learner's solver code, the baseline of ``make bench``.

``backends/`` (the Bellman kernels), ``hierarchy.py``, ``adjoint.py`` and ``objective.py``
are the solver as it was pinned for the speed comparison, imports rewritten to this
package; the rest (games, demonstrations, level inference) is the live ``qlk``.
:func:`benchmarks.tasks.baseline` evaluates one learner iteration with this copy and with
``qlk`` in the same process. Not part of the library; never edited except to re-pin.
"""
