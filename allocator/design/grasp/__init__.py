"""Grasp design: grasp points (and angles) on the object's boundary as NLP variables.

- `variables`: the grasp points as CasADi variables on the box's faces;
- `optimise`: `optimise_grasps`, IPOPT multi-start against a brute-force baseline.

May import: `allocator.design` (its `nlp`, `samples`), and what that may import.
"""
