"""Calibration sessions (``acc-hil calibrate TARGET``): tune a group of ECU parameters against an objective in SIL.

A session is a deterministic optimiser (particle swarm, coordinate descent or a sweep) that
proposes batches of candidate parameter sets; each candidate is evaluated on the session's
tuning scenarios (or step experiments) in a process pool, and its fitness goes back to the
optimiser. Every evaluation is recorded, so an interrupted session resumes by replaying the
optimiser over the recorded results to the same end an uninterrupted one reaches.

Modules: :mod:`.space` (the knobs and their bounds), :mod:`.pso`, :mod:`.descent`,
:mod:`.sweep` (the optimisers), :mod:`.experiments` (what one evaluation runs and measures,
worker side), :mod:`.steps` (the throttle loop's step experiment), :mod:`.targets` (the five
targets: knobs, objective, optimiser, default scenarios), :mod:`.runner` (budget, pool,
progress, Ctrl-C, resume, the session folder) and :mod:`.report` (figures and report.html).
"""
