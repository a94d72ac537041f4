"""MuJoCo as the judge of grasps that can slip (allocator/check/contact_sim.py).

The paper team holds its plate by four point contacts (problems/paper_omx4_pads.toml,
μ = 0.6, 30 N). At the scenario's limits λ* < 1 at most samples, so the runs here take
the limits × 3 (P5's u* ≤ 0.54 then). The default tests run 0.5–1 s; the slow ones one
whole cycle (5 s).

- P5's torque-minimal allocation planned on cones narrowed to 0.7 μ, gripping each
  contact with ≥ 2 N: every contact holds, slip < 0.1 mm;
- K1's allocation (it pulls on faces, the certificate says it slips): contacts are lost
  and the plate falls;
- P5's allocation as certified (on the boundary of arm3's cone, arm4 unloaded): it holds
  for a second, but over the cycle it slips by more than the 0.1 mm (slow);
- a scenario without contacts runs the weld path, bit for bit the same.
"""

from __future__ import annotations

import dataclasses
import functools
import tomllib

import mujoco
import numpy as np
import pytest

from allocator.arms.model import ArmModel
from allocator.arms.states import build_samples
from allocator.check.contact_model import ContactSettings, build_contact_model
from allocator.check.contact_sim import (
    HOLD_GAP,
    SLIP_LIMIT,
    ContactSimulationResult,
    narrowed,
    simulate_contacts,
)
from allocator.check.model import build_model
from allocator.check.simulate import SimulationResult, feed_forward, simulate
from allocator.check.validate import set_state
from allocator.errors import ScenarioError
from allocator.programs.contact import contact_slip
from allocator.report.files import read_csv
from allocator.scene.scenario import load_scenario, parse_scenario
from allocator.scene.trajectory import object_motion

from .problems import PAPER, PROBLEMS

PADS = PROBLEMS / "paper_omx4_pads.toml"
SCALE = 3.0  # torque limits × 3: P5's QP feasible with contacts along the whole circle
MARGIN, GRIP = 0.3, 2.0  # the feed-forward's cones at 0.7 μ, every contact pressed ≥ 2 N
MM = 1e-3  # [m]


def _short(scenario, duration: float):
    return dataclasses.replace(scenario, trajectory=dataclasses.replace(
        scenario.trajectory, duration=duration))


def _edited(path, edit):
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    edit(data)
    return parse_scenario(data, path.parent, str(path))


@functools.cache
def pads(duration: float | None = 1.0):
    s = load_scenario(PADS)
    return s if duration is None else _short(s, duration)


@functools.cache
def run(method: str, duration: float | None, margin: float = MARGIN, grip: float = GRIP,
        rate: float | None = None) -> ContactSimulationResult:
    return simulate_contacts(pads(duration), method, SCALE, friction_margin=margin,
                             grip=grip, rate=rate)


def test_the_pads_touch_the_faces_and_only_they_collide():
    s = pads()
    arms = tuple(ArmModel(a) for a in s.arms)
    c = build_contact_model(s, arms)
    m = c.team.model
    assert m.ngeom == len(s.arms) + 1 and m.npair == len(s.arms)
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == 0).all()
    assert (m.pair_dim == 3).all() and np.allclose(m.pair_friction[:, :2], 0.6)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.neq == 0
    assert c.team.weld_ids == (-1,) * 4
    welded = build_model(s, arms).model  # same bodies, same inertias
    np.testing.assert_array_equal(m.body_mass, welded.body_mass)
    np.testing.assert_array_equal(m.body_inertia, welded.body_inertia)
    plan, motion = build_samples(s, 20.0, arms), object_motion(s.trajectory, 20.0)
    d = mujoco.MjData(m)
    set_state(c.team, d, tuple(q[3] for q in plan.q), tuple(v[3] for v in plan.dq), motion, 3)
    mujoco.mj_forward(m, d)
    for g in c.pad_geoms:  # on the face at the grasp point, overlapping by the preload
        gap = mujoco.mj_geomDistance(m, d, g, c.box_geom, 1.0, None)
        assert gap == pytest.approx(-c.settings.preload, abs=1e-9)
    assert d.ncon == 4 and all(con.efc_address >= 0 for con in d.contact)


def test_soft_contacts_get_torsion_and_rigid_grasps_stay_welds():
    def edit(data):
        for a in data["arms"][:2]:
            a["grasp"].update(contact="soft", torsion=0.004)
        for k in ("contact", "mu", "normal_force_max"):
            data["arms"][3]["grasp"].pop(k)

    c = build_contact_model(_edited(PADS, edit))
    m = c.team.model
    assert m.npair == 3 and m.neq == 1 and c.contact_arms == (0, 1, 2)
    assert m.pair_dim.tolist() == [4, 4, 3]
    assert m.pair_friction[:2, 2].tolist() == [0.004, 0.004] and m.pair_friction[2, 2] == 0
    assert c.team.weld_ids[:3] == (-1, -1, -1) and c.team.weld_ids[3] >= 0
    assert m.equality(c.team.weld_ids[3]).name == "weld/arm4"


def test_p5_off_the_cone_boundary_holds_every_contact():
    r = run("P5_qp", 1.0)
    assert r.peak_slip < SLIP_LIMIT
    assert r.lost_at == (None,) * 4 and r.held.all()
    assert r.saturated_time == 0.0
    # every contact presses with about the grip or more, inside MuJoCo's cone
    assert (r.normal_force[1:] > 0.9 * GRIP).all()
    assert np.nanmax(r.cone_use[1:]) < 0.99
    assert r.peak_position_error < 0.01 * MM
    assert (r.separation < HOLD_GAP).all()


def test_k1_lets_go_of_the_plate():
    r = run("K1", 0.5, 0.0, 0.0)
    samples = build_samples(pads(0.5), None)
    ff = feed_forward(samples, "K1")
    assert contact_slip(samples.contacts, ff.wrenches, samples.d).any()  # the certificate
    assert r.peak_slip > 1 * MM
    assert any(t is not None and t < 0.1 for t in r.lost_at)
    assert "lost its contact" in r.summary()
    assert r.peak_position_error > 10 * MM  # the plate falls


def test_the_margin_and_the_grip_reach_the_feed_forward():
    samples = build_samples(pads(0.5), 20.0)
    bare, kept = feed_forward(samples, "P5_qp"), feed_forward(narrowed(samples, 0.0), "P5_qp")
    np.testing.assert_array_equal(bare.wrenches, kept.wrenches)
    gripped = feed_forward(narrowed(samples, MARGIN, GRIP), "P5_qp").wrenches
    n = samples.contacts.frames[:, :, 0][..., [0, 2]]  # inward normals in the x–z plane
    f = gripped[..., :2]
    fn = np.einsum("sij,sij->si", f, n)
    ft = np.abs(f[..., 0] * n[..., 1] - f[..., 1] * n[..., 0])
    assert (fn >= GRIP - 1e-6).all() and (ft <= 0.6 * (1 - MARGIN) * fn + 1e-6).all()
    fn_bare = np.einsum("sij,sij->si", bare.wrenches[..., :2], n)
    assert fn_bare.min() < 1e-6  # P5 alone leaves some contact unloaded
    assert not contact_slip(samples.contacts, gripped, samples.d).any()


def test_columns_summary_and_bad_input():
    r = run("P5_qp", 1.0)
    cols = r.columns()
    for a in r.contact_names:
        for key in ("slip", "normal_force", "cone_use", "separation", "held"):
            assert cols[f"{key}_{a}"].shape == r.t.shape
    j = r.contact_names.index("arm2")
    np.testing.assert_array_equal(cols["slip_arm2"], r.slip[:, j])
    line = r.summary().splitlines()[-1]
    assert line.startswith(f"largest slip {r.peak_slip * 1e3:.4g} mm at ")
    assert line.endswith("every contact held")
    for kw in ({"friction_margin": 1.0}, {"friction_margin": -0.1}, {"grip": -1.0},
               {"grip": float("inf")}, {"method": "nope"}, {"scale": 0.0}):
        with pytest.raises(ScenarioError):
            simulate_contacts(pads(0.1), **kw)
    with pytest.raises(ScenarioError, match="no grasp has a contact"):
        build_contact_model(load_scenario(PAPER))


def test_contact_free_scenarios_keep_the_weld_path_bit_for_bit():
    s = _short(load_scenario(PAPER), 0.5)

    def rigid(data):
        for a in data["arms"]:
            a["grasp"]["contact"] = "rigid"

    r0 = simulate(s, rate=20.0, step=0.005)
    r1 = simulate(_short(_edited(PAPER, rigid), 0.5), rate=20.0, step=0.005)
    assert type(r0) is SimulationResult and type(r1) is SimulationResult
    assert r0.columns().keys() == r1.columns().keys()
    for k, v in r0.columns().items():
        np.testing.assert_array_equal(r1.columns()[k], v, err_msg=k)
    assert r0.loop_rate == r1.loop_rate and r0.saturated_time == r1.saturated_time
    assert r0.peak_position_error < 0.01 * MM  # the welds' rigid solve (not MuJoCo's steps)
    # and a scenario with contacts goes to MuJoCo's contacts
    assert isinstance(simulate(pads(0.05), scale=SCALE), ContactSimulationResult)


def test_the_step_is_capped_and_converges():
    coarse = run("P5_qp", 1.0)
    assert coarse.step == pytest.approx(ContactSettings().timestep, rel=1e-12)  # 2 ms asked
    fine = simulate_contacts(pads(1.0), "P5_qp", SCALE, step=1.25e-4, friction_margin=MARGIN,
                             grip=GRIP)
    assert fine.step == pytest.approx(1.25e-4, rel=1e-12)
    assert fine.peak_slip < SLIP_LIMIT and fine.lost_at == (None,) * 4
    assert abs(fine.peak_position_error - coarse.peak_position_error) < 0.001 * MM


def _cli(capsys, *args: str) -> tuple[int, str, str]:
    from allocator.cli import main

    code = main(["simulate", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_prints_the_slip_line_and_writes_its_columns(tmp_path, capsys):
    short = tmp_path / "short.toml"
    short.write_text(PADS.read_text().replace("duration = 10.0", "duration = 0.5").replace(
        'urdf = "robots/', f'urdf = "{PROBLEMS / "robots"}/'))
    code, out, err = _cli(capsys, str(short), "--scale-limits", "3", "--friction-margin",
                          "0.3", "--grip", "2", "--rate", "20", "--out", str(tmp_path / "o"))
    assert code == 0, err
    assert "largest slip" in out and "every contact held" in out
    assert "not simulated" not in out
    table = read_csv(tmp_path / "o" / "simulate.csv")
    assert table["slip_arm1"].shape == table["t"].shape
    assert table["slip_arm1"].max() < SLIP_LIMIT and (table["held_arm3"] == 1).all()
    png = (tmp_path / "o" / "simulate.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_figure_has_a_slip_row_for_contacts():
    from allocator.report.simulation import simulation_figure

    fig = simulation_figure([run("P5_qp", 1.0)])
    try:
        assert len(fig.axes) == 4  # tracking (and its twin), drives, slip
        slip = next(ax for ax in fig.axes if ax.get_ylabel().startswith("slip"))
        assert slip.get_yscale() == "log" and len(slip.get_lines()) == 5  # 4 arms, 0.1 mm
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


@pytest.mark.parametrize("args", [("--friction-margin", "1"), ("--friction-margin", "x"),
                                  ("--grip", "-2"), ("--grip", "nan")])
def test_cli_bad_contact_options_are_one_line(args, tmp_path, capsys):
    out = tmp_path / "o"
    code, _, err = _cli(capsys, str(PADS), *args, "--out", str(out))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("allocator: error: ")
    assert args[0] in lines[0] and not out.exists()


def test_cli_contact_options_need_contacts(tmp_path, capsys):
    code, _, err = _cli(capsys, str(PAPER), "--grip", "2", "--out", str(tmp_path / "o"))
    assert code == 2 and err.strip().startswith("allocator: error: --grip: is for grasps")


@pytest.mark.slow
def test_one_cycle_p5_off_the_boundary_holds_and_as_certified_slips():
    held = run("P5_qp", 5.0, rate=None)
    assert held.peak_slip < SLIP_LIMIT and held.lost_at == (None,) * 4
    assert held.peak_position_error < 0.01 * MM
    bare = run("P5_qp", 5.0, 0.0, 0.0)
    # on the boundary of arm3's cone, arm4 carrying nothing: the plate creeps out
    assert bare.peak_slip > SLIP_LIMIT
    assert bare.saturated_time == 0.0  # not for want of torque


@pytest.mark.slow
def test_one_cycle_k1_loses_every_contact():
    r = run("K1", 5.0, 0.0, 0.0)
    assert all(t is not None for t in r.lost_at) and r.peak_slip > 1 * MM
