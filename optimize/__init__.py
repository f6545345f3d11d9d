"""Gradient-based design of the four-bar knee (b1..b4) for a gentler, more efficient passive walker.

Reading order: :mod:`optimize.params` (design variables -> always-assembling linkages),
:mod:`optimize.objectives` (impact and efficiency on the periodic gait, gradients by the implicit
function theorem), :mod:`optimize.loop` (optax Adam with warm-started gaits), :mod:`optimize.report`
(verification by a plain 100-step walk, comparison with Table I, plots), :mod:`optimize.cli`.
Depends on :mod:`jaxwalk`; nothing in :mod:`jaxwalk` imports it.
"""
