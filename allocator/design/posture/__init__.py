"""Posture design: the null-space postures of redundant arms that maximise λ*.

- `pipeline`: the numeric pipeline for given postures (the baseline's evaluator);
- `nlp`: the posture program in CasADi; `search`: random-posture baseline;
- `design`: `design_posture`, IPOPT from several starts, checked against the baseline.

May import: `allocator.design` (its `nlp`), `allocator.arms`, `allocator.programs`,
`allocator.solvers`, casadi.
"""
