"""Contacts that can slip, as rows of the programs on wrenches, and their check.

`ContactRows` is the block P4, P5 (LP and QP) and P7 stack where the team has contacts
(`allocator.contacts`, `Team.contacts`). Per grasp i with inward normal n, tangents t1, t2
(world axes, at each sample) and h_i = (f, m) the wrench the arm applies at its grasp:

==========  ========================================================================
plane       t_y = 0 (a point contact transmits no moment), f_min ≤ n·f ≤ f_max, and the
            cone's two rays ±t·f − μ n·f ≤ 0 (t ⟂ n in the x–z plane); a soft contact is
            a point contact there (its torsion is about n, which lies in the plane)
space       point: m = 0; f_min ≤ n·f ≤ f_max; the pyramid of m faces inscribed in the cone,
            d_k·f ≤ μ cos(π/m) n·f, d_k = cos φ_k t1 + sin φ_k t2, φ_k = (2k + 1) π / m.
            soft: t1·m = t2·m = 0 and ±n·m − γ n·f ≤ 0 besides
==========  ========================================================================

f_min is 0 unless `ContactModel.normal_force_min` asks for a least grip. The pyramid
lies inside the cone, so an LP's optimum is a certified lower bound of the
cone's. `contact_slip` checks an allocation against the exact cone (every certificate's
contact part).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..contacts import Contacts
from .blocks import Block
from .stacked import ClosedForms, Stacked

if TYPE_CHECKING:
    from .lp import BlockLP

SLIP_TOL = 1e-7  # [N, N·m] relative to max(1, |f|): the check's slack


def _pyramid(sides: int) -> tuple[np.ndarray, float]:
    """Face directions (sides, 2) in (t1, t2) and the factor cos(π/m) of μ."""
    phi = (2 * np.arange(sides) + 1) * np.pi / sides
    return np.stack([np.cos(phi), np.sin(phi)], axis=1), float(np.cos(np.pi / sides))


class ContactRows(Block):
    """The grasps' contact rows on the wrench variable ``var`` (module docstring).

    ``cone``: in space, the name of a variable (N, 3) that takes the exact cone instead of
    the pyramid: z_i = (μ n·f, t1·f, t2·f) (three equality rows) with z_i in a
    second-order cone (`Block.cones`, for a conic backend: Clarabel); a weld's z_i is 0.
    """

    def __init__(self, var: str = "h", cone: str | None = None) -> None:
        self.var, self.cone = var, cone

    def _exact(self, lp: BlockLP) -> bool:
        return self.cone is not None and lp.team.d == 6

    def _arm_rows(self, lp: BlockLP, i: int) -> int:
        model, d = lp.team.contacts, lp.team.d
        assert model is not None
        kind = model.kind[i]
        if kind == "rigid":
            return 0
        if d == 3:
            return 4
        return (4 if kind == "point" else 5) + (3 if self._exact(lp) else model.cone_sides)

    def size(self, lp: BlockLP) -> int:
        """See `Block.size`."""
        self.rows = sum(self._arm_rows(lp, i) for i in range(lp.team.n_arms))
        return self.rows

    def place(self, lp: BlockLP, row0: int) -> None:
        """See `Block.place`: the bounds, and the moment rows' constant entries."""
        super().place(lp, row0)
        model, d, n = lp.team.contacts, lp.team.d, lp.n
        assert model is not None
        h = lp.column(self.var).reshape(lp.team.n_arms, d)
        exact = self._exact(lp)
        z = lp.column(self.cone).reshape(lp.team.n_arms, 3) if exact and self.cone else None
        self._cones: list[np.ndarray] = []
        self._plan: list[tuple[int, int, str]] = []  # (arm, first row, kind)
        flats: list[np.ndarray] = []
        row = row0
        for i in range(lp.team.n_arms):
            rows = self._arm_rows(lp, i)
            if not rows:
                if z is not None:  # a weld has no cone: its z is 0
                    lp.bl[:, z[i]] = lp.bu[:, z[i]] = 0.0
                continue
            kind = model.kind[i]
            if z is not None:  # the last three rows: z_i − (μ n·f, t1·f, t2·f) = 0
                last = row + rows - 3 + np.arange(3)
                lp.A[:, last, z[i]] = 1.0
                lp.equalities(slice(int(last[0]), int(last[-1]) + 1))
                self._cones.append(z[i].copy())
            low = 0.0 if model.normal_force_min is None else model.normal_force_min[i]
            self._plan.append((i, row, kind))
            f, m = (h[i, :2], h[i, 2:]) if d == 3 else (h[i, :3], h[i, 3:])
            bu, bl = lp.bu[:, n + row:n + row + rows], lp.bl[:, n + row:n + row + rows]
            if d == 3:  # t_y = 0; 0 ≤ n·f ≤ f_max; two rays
                lp.A[:, row, m[0]] = 1.0
                lp.equalities(slice(row, row + 1))
                bl[:, 0] = bu[:, 0] = 0.0
                bl[:, 1], bu[:, 1] = low, model.normal_force_max[i]
                bu[:, 2:4] = 0.0
                flats += [(row + r) * n + f for r in (1, 2, 3)]
            elif kind == "point":  # m = 0; 0 ≤ n·f ≤ f_max; the pyramid
                for r in range(3):
                    lp.A[:, row + r, m[r]] = 1.0
                lp.equalities(slice(row, row + 3))
                bl[:, :3] = bu[:, :3] = 0.0
                bl[:, 3], bu[:, 3] = low, model.normal_force_max[i]
                bu[:, 4:] = 0.0
                flats += [(row + r) * n + f for r in range(3, rows)]
            else:  # soft: t1·m = t2·m = 0; ±n·m − γ n·f ≤ 0; 0 ≤ n·f ≤ f_max; the pyramid
                lp.equalities(slice(row, row + 2))
                bl[:, :2] = bu[:, :2] = 0.0
                bu[:, 2:4] = 0.0
                bl[:, 4], bu[:, 4] = low, model.normal_force_max[i]
                bu[:, 5:] = 0.0
                flats += [(row + r) * n + m for r in range(2)]
                flats += [(row + r) * n + np.concatenate([m, f]) for r in (2, 3)]
                flats += [(row + r) * n + f for r in range(4, rows)]
            if z is not None:  # its rows' bounds are 0: equalities, not the pyramid's ≤ 0
                lp.bl[:, n + row + rows - 3:n + row + rows] = 0.0
            row += rows
        self._flat = np.concatenate(flats) if flats else np.zeros(0, np.intp)

    def cones(self, lp: BlockLP) -> tuple[np.ndarray, ...]:
        """See `Block.cones`: z_i0 ≥ ‖(z_i1, z_i2)‖ per contact, with ``cone``."""
        return tuple(self._cones)

    def fill(self, lp: BlockLP, st: Stacked, cf: ClosedForms | None) -> None:
        """See `Block.fill`: every entry that holds a normal or a tangent."""
        if not self._plan:
            return
        F = st.contact_frames
        if F is None:
            raise ValueError("a team with contacts needs the samples' contact frames")
        model, d = lp.team.contacts, lp.team.d
        assert model is not None
        S = len(st)
        parts: list[np.ndarray] = []
        for i, _, kind in self._plan:
            mu = model.mu[i]
            nrm, t1, t2 = F[:, i, 0], F[:, i, 1], F[:, i, 2]
            if d == 3:
                nv = nrm[:, [0, 2]]
                nv = nv / np.linalg.norm(nv, axis=1, keepdims=True)
                tv = np.stack([-nv[:, 1], nv[:, 0]], axis=1)
                parts += [nv, tv - mu * nv, -tv - mu * nv]
                continue
            if self._exact(lp):  # z_i − (μ n·f, t1·f, t2·f) = 0
                pyramid = [-mu * nrm, -t1, -t2]
            else:
                dirs, shrink = _pyramid(model.cone_sides)
                pyramid = [a * t1 + b * t2 - mu * shrink * nrm for a, b in dirs]
            if kind == "point":
                parts += [nrm, *pyramid]
            else:
                g = model.torsion[i]
                parts += [t1, t2, np.concatenate([nrm, -g * nrm], axis=1),
                          np.concatenate([-nrm, -g * nrm], axis=1), nrm, *pyramid]
        lp.A2[:S, self._flat] = np.concatenate(parts, axis=1)

    def dynamic(self, lp: BlockLP) -> np.ndarray:
        """See `Block.dynamic`."""
        return self._flat


def contact_slip(contacts: Contacts, wrenches: np.ndarray, d: int) -> np.ndarray:
    """(S, N) bool: where arm i's h_i (S, N, d) leaves its contact (exact cone, `SLIP_TOL`).

    Outside means pulling (n·f < 0), ‖f_t‖ > μ n·f, n·f > f_max, a moment a point contact
    cannot give, or a soft contact's |n·m| > γ n·f. A weld never slips.
    """
    model, F = contacts.model, contacts.stacked().frames
    S, N = wrenches.shape[:2]
    out = np.zeros((S, N), bool)
    for i, kind in enumerate(model.kind):
        if kind == "rigid":
            continue
        h = wrenches[:, i]
        if d == 3:
            f = np.stack([h[:, 0], np.zeros(S), h[:, 1]], axis=1)
            moment_bad = np.abs(h[:, 2])
            m_n = np.zeros(S)
        else:
            f, m = h[:, :3], h[:, 3:]
            m_n = np.einsum("sj,sj->s", m, F[:, i, 0])
            if kind == "point":
                moment_bad = np.linalg.norm(m, axis=1)
            else:
                moment_bad = np.linalg.norm(m - m_n[:, None] * F[:, i, 0], axis=1)
        fn = np.einsum("sj,sj->s", f, F[:, i, 0])
        ft = np.linalg.norm(f - fn[:, None] * F[:, i, 0], axis=1)
        tol = SLIP_TOL * np.maximum(1.0, np.linalg.norm(f, axis=1))
        gamma = model.torsion[i] if kind == "soft" and d == 6 else 0.0
        out[:, i] = ((fn < -tol) | (ft > model.mu[i] * fn + tol) |
                     (fn > model.normal_force_max[i] + tol) | (moment_bad > tol) |
                     (np.abs(m_n) > gamma * np.maximum(fn, 0.0) + tol))
    return out
