"""The MuJoCo model of a scenario whose grasps can slip: pads pressing on the object's box.

It is the team of :mod:`allocator.check.model` (the same arms, object and grasp sites),
with two changes where a grasp has a contact (``contact = "point"`` or ``"soft"``,
`allocator.scene.contact.ContactSpec`):

- no weld: a pad instead, a sphere of radius r (`ContactSettings.pad_radius`) on the
  arm's end-effector body, its centre at the grasp point − (r − δ) n (n the inward normal,
  object frame), so that it touches the face at the grasp point when the end effector is
  on its grasp frame; δ = `ContactSettings.preload` (10 nm, below the contacts' rest
  penetration) makes every pad's contact active at t = 0 instead of the first pads whose
  distance rounds below 0;
- the object gets a box geom of ``scenario.object`` box size, centred on its CoM frame.

Only the explicit pad–box pairs collide (every geom has contype = conaffinity = 0), with
MuJoCo's elliptic cone (``cone = "elliptic"``), condim 3 (point: f_n, two tangential
forces, ‖f_t‖ ≤ μ f_n) or condim 4 (soft: besides, the moment about the normal,
|m_n| ≤ γ f_n, MuJoCo's torsional coefficient set to the scenario's ``torsion`` γ [m]),
friction μ from the scenario. Rigid grasps of the same scenario stay welds. The pads and
the box have no mass (density 0): the bodies keep their URDF and scenario inertias.

MuJoCo's contacts are soft (its "soft constraint" model): the constraint acceleration is
a₁ = (1 − d) a₀ − d (b v + k r) with a₀ the unconstrained one, b = 2 / (d_max τ),
k = d / (d_max² τ² ζ²) (``solref`` = (τ, ζ)) and the impedance d from ``solimp``. At rest
a contact therefore penetrates by r ≈ (1 − d) / d · a₀ / k, and the friction rows, which
have no position term, creep at v ≈ (1 − d) / d · a₀ / b, the friction's (1 − d) divided
by ``impratio``. The defaults make both small:

- ``solref = (2 h, 1)`` with h = `ContactSettings.timestep` = 0.25 ms: the smallest time
  constant MuJoCo accepts without its ``refsafe`` clamp (τ ≥ 2 h), critically damped, so
  k = 4e6 /s², b = 4000 /s;
- ``solimp = (0.99, 0.99, 0.001, 0.5, 2)``: d = 0.99 at any depth. Not MuJoCo's largest
  (0.9999): with four pads squeezing one box through arms that repeat constraint rows,
  d = 0.9999 made the normal force chatter from step to step (0 to 3 × its mean on the
  paper plate), and a pad that lets go for a step slides; at 0.99 it stays within 0.1 %;
- ``impratio = 100``: friction a hundred times stiffer than the normal;
- ``integrator = "IMPLICITFAST"`` (MuJoCo's implicit-in-velocity Euler, stable with
  the URDF damping and the stiff contacts), the Newton solver to a tolerance of 1e-12.

With a₀ ~ 100 m/s² (an arm of a few hundred grams pushed by its grip), these give a
penetration near 0.25 µm (measured: at most 1.6 µm on the paper plate) and a creep near
2.5e-6 m/s (13 µm over a 5 s cycle; measured: 6 µm), below the 0.1 mm a slip is judged
against; what
`allocator.check.contact_sim` measures on the bundled scenarios is in README.md. MuJoCo's
``margin`` and ``gap`` stay 0: a contact acts where the pad's sphere and the box overlap
(a margin would move the contact's surface out by that much).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..arms.model import ArmModel
from ..errors import ScenarioError
from ..scene.scenario import Scenario, rpy_matrix
from .model import MujocoSettings, TeamModel, compile_team, team_spec


@dataclass(frozen=True)
class ContactSettings:
    """MuJoCo options of a run with contacts (module docstring for why these values).

    Attributes:
        timestep: MuJoCo's step h [s]; a run's step is at most this.
        solref_ratio: the contacts' time constant τ over h (τ = ratio · h; MuJoCo
            needs ≥ 2); dampratio ζ.
        solimp: the contacts' impedance (d_min, d_max, width [m], midpoint, power).
        impratio: friction-to-normal impedance ratio (elliptic cones).
        pad_radius: r [m] of each pad's sphere.
        preload: δ [m], the pad's overlap with the face on its grasp frame.
        integrator, solver, tolerance, iterations: MuJoCo's options.
        weld_solref: the time constant over h and dampratio of the welds of rigid
            grasps beside the contacts (MuJoCo's own soft welds in this run).
    """

    timestep: float = 2.5e-4
    solref_ratio: float = 2.0
    dampratio: float = 1.0
    solimp: tuple[float, float, float, float, float] = (0.99, 0.99, 0.001, 0.5, 2.0)
    impratio: float = 100.0
    pad_radius: float = 0.003
    preload: float = 1e-8
    integrator: str = "IMPLICITFAST"
    solver: str = "NEWTON"
    tolerance: float = 1e-12
    iterations: int = 200
    weld_solref: tuple[float, float] = (2.0, 1.0)
    diagexact: bool = True
    noslip_iterations: int = 0

    def solref(self, step: float) -> tuple[float, float]:
        """The contacts' (τ, ζ) at MuJoCo step ``step`` [s]."""
        return self.solref_ratio * step, self.dampratio

    def as_dict(self) -> dict[str, object]:
        """The settings by name, for reports."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class ContactTeam:
    """The compiled model with contacts and where its pads are.

    Attributes:
        team: the model and its addresses (`allocator.check.model.TeamModel`; a contact
            arm's weld id is −1).
        contact_arms: indices of the arms that hold by a contact.
        pad_geoms: per contact arm, its pad's geom id; box_geom the object's.
        normals: (C, 3) inward unit normals in the object frame, per contact arm.
        kinds: per contact arm, ``point`` or ``soft``; mu its μ.
        settings: the options used; step the MuJoCo step [s].
    """

    team: TeamModel
    contact_arms: tuple[int, ...]
    pad_geoms: tuple[int, ...]
    box_geom: int
    normals: np.ndarray
    kinds: tuple[str, ...]
    mu: np.ndarray
    settings: ContactSettings
    step: float


def build_contact_model(scenario: Scenario, arms: tuple[ArmModel, ...] | None = None,
                        settings: ContactSettings | None = None,
                        step: float | None = None) -> ContactTeam:
    """Compile the model with pads and the object's box (module docstring).

    ``step``: MuJoCo's timestep [s] (default ``settings.timestep``).

    Raises:
        ScenarioError: no grasp has a contact, or the object has no box.
    """
    s = settings or ContactSettings()
    h = float(step if step is not None else s.timestep)
    arms = arms or tuple(ArmModel(a) for a in scenario.arms)
    contact = [a.spec.contact for a in arms]
    which = tuple(i for i, c in enumerate(contact) if c is not None)
    if not which:
        raise ScenarioError(scenario.path, "arms", "no grasp has a contact: simulate it with "
                            "welds (allocator.check.simulate.simulate)")
    box = scenario.object.size
    if box is None:
        raise ScenarioError(scenario.path, "object.box", "a run with contacts needs the "
                            "object's box: the pads press on its faces")
    weld = MujocoSettings(solref=(s.weld_solref[0] * h, s.weld_solref[1]),
                          solimp=s.solimp, diagexact=s.diagexact, solver=s.solver,
                          tolerance=s.tolerance, iterations=s.iterations,
                          integrator=s.integrator)
    spec = team_spec(scenario, arms, weld, tuple(c is None for c in contact))
    obj = spec.body("object")
    obj.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=np.asarray(box, float) / 2,
                 contype=0, conaffinity=0, density=0.0)
    specs = [c for c in contact if c is not None]
    for i, c in zip(which, specs, strict=True):
        a = arms[i].spec
        R = rpy_matrix(a.grasp_rpy_deg)  # grasp (= end-effector) frame in the object frame
        ee = spec.site(f"{a.name}/grasp").parent
        ee.add_geom(name=f"pad/{a.name}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    size=[s.pad_radius, 0, 0], pos=R.T @ (-(s.pad_radius - s.preload) * c.normal),
                    contype=0, conaffinity=0, density=0.0)
        soft = c.kind == "soft"
        spec.add_pair(name=f"contact/{a.name}", geomname1=f"pad/{a.name}", geomname2="box",
                      condim=4 if soft else 3,
                      friction=[c.mu, c.mu, c.torsion if soft else 0.0, 0.0, 0.0],
                      solref=list(s.solref(h)), solimp=list(s.solimp))
    team = compile_team(scenario, spec, arms, weld)
    m = team.model
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    m.opt.impratio = s.impratio
    m.opt.timestep = h
    m.opt.noslip_iterations = s.noslip_iterations
    m.opt.jacobian = mujoco.mjtJacobian.mjJAC_AUTO
    return ContactTeam(team=team, contact_arms=which,
                       pad_geoms=tuple(m.geom(f"pad/{arms[i].name}").id for i in which),
                       box_geom=m.geom("box").id,
                       normals=np.array([c.normal for c in specs], float),
                       kinds=tuple(c.kind for c in specs),
                       mu=np.array([c.mu for c in specs], float), settings=s, step=h)
