"""Closed-loop simulation against SWMM: event copies, forecast, KPIs, mass balance, traces.

The oct2005 event takes about 0.4 s per SWMM run; results are shared through module fixtures and
the perfect-forecast cache lives in the session work directory (tests/conftest.py).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from solver.controllers import CONTROLLERS, Action, Prediction, StaticController, make_controller
from solver.evaluation import PREDICTING, TraceNames
from solver.forecast import ForecastWindow, InflowForecast, synthetic
from solver.network import Network
from solver.plant import RunParams, SimulationResult, closed_loop, perfect_forecast, run
from solver.studies import run_members
from solver.swmm import SimulationError, read_report, read_sections, write_event_copy

EVENT = "oct2005"
STEPS = 1151  # 10/19/2005 00:00 .. 10/22/2005 23:55 in 300 s steps


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def actual(network: Network, sim_workdir: Path) -> InflowForecast:
    return perfect_forecast(network, EVENT, sim_workdir)


@pytest.fixture(scope="module")
def loops(
    network: Network, sim_workdir: Path, actual: InflowForecast, tmp_path_factory
) -> dict[str, tuple[SimulationResult, Path]]:
    """static, bc and efd on oct2005 through closed_loop, with their .rpt kept for checks."""
    out = {}
    d = tmp_path_factory.mktemp("loops")
    for name in ("static", "bc", "efd"):
        inp = write_event_copy(network.inp_path, d / f"{name}.inp", network.event(EVENT))
        res = closed_loop(network, make_controller(name, network), inp, None, actual=actual)
        out[name] = (res, inp.with_suffix(".rpt"))
    return out


class _Runs:
    """run() results by controller name, computed on first use (mpc/ccmpc take seconds)."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self.done: dict[str, SimulationResult] = {}

    def __getitem__(self, name: str) -> SimulationResult:
        if name not in self.done:
            self.done[name] = run(RunParams(event=EVENT, controller=name), self.workdir)
        return self.done[name]


@pytest.fixture(scope="module")
def runs(sim_workdir: Path) -> _Runs:
    return _Runs(sim_workdir)


#: every controller; the optimizing ones are marked slow (a few seconds each)
ALL_CONTROLLERS = [
    pytest.param(c, marks=pytest.mark.slow) if c in ("mpc", "ccmpc") else c for c in CONTROLLERS
]


# --------------------------------------------------------------------------------------------
# .inp copies


@pytest.mark.parametrize("event", ["aug2000", "oct2000", "oct2005", "aug2008"])
def test_event_copy_points_gauges_and_dates(network: Network, tmp_path: Path, event: str) -> None:
    before = _sha(network.inp_path)
    ev = network.event(event)
    copy = write_event_copy(network.inp_path, tmp_path / f"{event}.inp", ev)
    sec = read_sections(copy)
    gauges = {row[0]: row[5] for row in sec["RAINGAGES"]}
    assert gauges == {g: f"{event}raingage{g[2:]}" for g in ("RG1", "RG2", "RG3", "RG4")}
    opts = {row[0].upper(): row[1] for row in sec["OPTIONS"]}
    assert opts["START_DATE"] == ev.start.strftime("%m/%d/%Y")
    assert opts["REPORT_START_DATE"] == ev.start.strftime("%m/%d/%Y")
    assert opts["END_DATE"] == ev.end.strftime("%m/%d/%Y")
    assert opts["START_TIME"] == "00:00:00" and opts["END_TIME"] == "23:55:00"
    # SWMM reads the same dates from the copy
    from pyswmm import Simulation

    with Simulation(str(copy)) as sim:
        assert sim.start_time == ev.start and sim.end_time == ev.end
    assert _sha(network.inp_path) == before  # the shipped model is untouched
    assert copy.parent == tmp_path


# --------------------------------------------------------------------------------------------
# The loop itself


def test_traces_and_timings(network: Network, loops, actual: InflowForecast) -> None:
    res, _ = loops["bc"]
    tr = res.traces
    assert {len(v) for v in tr.values()} == {STEPS}
    assert all(v.dtype == float for v in tr.values())
    np.testing.assert_allclose(tr["time"], np.arange(STEPS) * network.dt)
    expected = {"time", "solve_time", "solved", "fallback"}
    expected |= {f"V_{t.name}" for t in network.tanks}
    for o in ("V2", "V3", "V4", "V6"):
        expected |= {f"{k}_{o}" for k in ("setting", "planned", "realized", "realized_mean")}
    expected |= {f"cso_{label}" for _, label, _ in network.structures()}
    for w in ("w1", "w2", "w3", "w4", "w5", "w6"):
        expected |= {f"w_mean_{w}", f"w_std_{w}", f"w_actual_{w}"}
    assert set(tr) == expected
    np.testing.assert_allclose(tr["setting_V2"], 0.2366)  # base case: fixed settings
    assert (tr["fallback"] == 0).all() and res.timings["fallbacks"] == 0
    assert np.isnan(tr["planned_V2"]).all()  # no plan from a rule-based controller
    assert (tr["w_mean_w1"] == 0).all()  # rule-based: zero window
    np.testing.assert_array_equal(tr["w_actual_w3"], actual.mean[:, 2])
    assert tr["V_T1"][0] == pytest.approx(0.0, abs=1e-3)
    # the CSO traces are mean rates over each step: they integrate to the KPI volumes
    for label, vol in res.kpis.cso.items():
        assert tr[f"cso_{label}"].sum() * network.dt == pytest.approx(vol, rel=1e-9, abs=1e-6)
    t = res.timings
    assert t["steps"] == STEPS and t["solves"] == 0 and t["solver_s"] == 0
    assert 0 < t["swmm_s"] < t["loop_s"] < t["wall_s"]
    json.dumps(res.to_dict(traces=True), allow_nan=False)  # JSON-safe, NaN -> null
    again = SimulationResult.from_dict(json.loads(json.dumps(res.to_dict(traces=True))))
    assert again.kpis == res.kpis
    np.testing.assert_array_equal(again.traces["planned_V2"], tr["planned_V2"])


def test_the_trace_catalogue_lists_exactly_the_names_of_a_run(network: Network, loops) -> None:
    names = TraceNames(network)
    for res, _ in loops.values():
        assert list(res.traces) == names.all(predictions=False)
        always = [fam for fam in names.catalogue() if fam["controllers"] is None]
        assert {n for fam in always for n in fam["names"]} == set(res.traces)


class _Predicting:
    """A made-up 'mpc': fixed settings and a one-step-ahead prediction in its info."""

    name = "mpc"
    horizon = 2

    def __init__(self, network: Network) -> None:
        self.n = len(network.tanks)

    def reset(self) -> None:
        pass

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        return Action({}, prediction=Prediction(np.zeros(self.n), volumes + 1.0, volumes + 2.0))


def test_predicting_controllers_add_the_prediction_traces(
    network: Network, actual: InflowForecast, tmp_path: Path
) -> None:
    assert "mpc" in PREDICTING
    inp = write_event_copy(network.inp_path, tmp_path / "pred.inp", network.event(EVENT))
    res = closed_loop(network, _Predicting(network), inp, actual, actual=actual)
    names = TraceNames(network)
    assert list(res.traces) == names.all(predictions=True)
    assert {n for fam in names.catalogue() for n in fam["names"]} == set(res.traces)
    np.testing.assert_array_equal(res.traces["pred_V_T3"], res.traces["V_T3"] + 1.0)
    np.testing.assert_array_equal(res.traces[names.pred_upper("T1")], res.traces["V_T1"] + 2.0)
    assert (res.traces["pred_cso_T6"] == 0.0).all()
    assert (res.traces["setting_V2"] == 1.0).all()  # no settings given: fully open


class _Probe:
    """A made-up controller: records what it is given, plans, 'solves' every other step."""

    name = "probe"
    horizon = 5

    def __init__(self) -> None:
        self.seen: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1
        self.seen.clear()

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        self.seen.append((t, volumes, forecast.mean.copy()))
        k = len(self.seen) - 1
        solved = k % 2 == 0
        return Action(
            {"V2": 1.7, "V3": -0.2, "V4": 0.5, "V6": 0.25},  # out of range: clipped
            planned_flow={"V2": 0.1, "V3": 0.2, "V4": 0.3, "V6": 0.4},
            solve_time=0.001 if solved else 0.0,
            solved=solved,
        )


def test_closed_loop_with_any_controller(network: Network, actual, tmp_path: Path) -> None:
    fc = synthetic(actual, scale=1.1, bound=0.3)
    ctrl = _Probe()
    inp = write_event_copy(network.inp_path, tmp_path / "probe.inp", network.event(EVENT))
    res = closed_loop(network, ctrl, inp, fc, actual=actual)
    tr = res.traces
    assert ctrl.resets == 1 and len(ctrl.seen) == STEPS
    for k in (0, 1, 500, STEPS - 5, STEPS - 4, STEPS - 1):  # inside the table and past its end
        t, volumes, mean = ctrl.seen[k]
        assert t == k * network.dt
        np.testing.assert_array_equal(mean, fc.window(k, 5).mean)
        np.testing.assert_array_equal(volumes, [tr[f"V_{tk.name}"][k] for tk in network.tanks])
    np.testing.assert_array_equal(tr["w_mean_w2"], fc.mean[:, 1])
    np.testing.assert_array_equal(tr["w_std_w6"], fc.std[:, 5])
    assert (tr["setting_V2"] == 1.0).all() and (tr["setting_V3"] == 0.0).all()
    assert (tr["planned_V6"] == 0.4).all()
    assert (tr["realized_V3"] == 0.0).all()  # closed orifice
    assert res.timings["solves"] == (STEPS + 1) // 2
    assert res.timings["solver_s"] == pytest.approx(0.001 * ((STEPS + 1) // 2))
    assert inp.with_suffix(".rpt").is_file() and not inp.with_suffix(".out").exists()
    with pytest.raises(ValueError, match="forecast must cover"):
        closed_loop(network, ctrl, inp, InflowForecast(("a",), np.zeros((3, 1)), np.zeros((3, 1))))


@pytest.mark.parametrize("name", ["static", "bc"])
def test_orifice_flow_matches_swmm(network: Network, loops, name: str) -> None:
    """Orifice.flow (what the MPC inverts into settings) against SWMM's orifice flow.

    The realized flow at the end of step k belongs to the depth at the end of step k, which is
    the volume the controller sees at step k+1. Compared where the tank is deeper than 1 m.
    """
    tr = loops[name][0].traces
    for tank in network.controlled:
        o = tank.orifice
        depth = tr[f"V_{tank.name}"][1:] / tank.area
        setting = tr[f"setting_{o.name}"][:-1]
        swmm = tr[f"realized_{o.name}"][:-1]
        deep = depth > 1.0
        assert deep.sum() > 50, f"{tank.name} is too rarely deep to test"
        model = np.array([o.flow(s, d) for s, d in zip(setting[deep], depth[deep], strict=True)])
        rel = np.abs(swmm[deep] - model) / model
        assert rel.max() < 0.03, f"{o.name}: Orifice.flow off by {rel.max():.1%}"
        # and the inversion gives the setting back
        for s, d, q in list(zip(setting[deep], depth[deep], model, strict=True))[::25]:
            assert o.setting_for_flow(q, d) == pytest.approx(s, abs=1e-6)


def test_kpis_match_report(network: Network, loops) -> None:
    """Flooding per structure and WWTP volume against SWMM's .rpt summaries (within 0.1 %).

    The report prints 10^6 litres with 3 decimals, so 0.5 m3 of rounding is allowed as well.
    """
    for res, rpt_path in loops.values():
        rpt = read_report(rpt_path)
        k = res.kpis
        for node, label, _ in network.structures():
            assert k.cso[label] == pytest.approx(rpt.flooding.get(node, 0.0), rel=1e-3, abs=0.5)
        for node, vol in k.other_flooding.items():
            assert vol == pytest.approx(rpt.flooding[node], rel=1e-3, abs=0.5)
        assert set(rpt.flooding) <= {n for n, _, _ in network.structures()} | set(k.other_flooding)
        assert k.wwtp == pytest.approx(rpt.outfalls[network.wwtp_outfall], rel=1e-3)
        assert k.continuity == pytest.approx(
            rpt.continuity | {"runoff_continuity_error_pct": rpt.runoff_continuity_error_pct}
        )


@pytest.mark.parametrize("name", ALL_CONTROLLERS)
def test_mass_balance(runs: _Runs, name: str) -> None:
    """inflow = storage change + all flooding + WWTP, within SWMM's own continuity error.

    Tolerance: |imbalance| <= |continuity error %| / 100 * inflow + 0.5 % of inflow. And the
    KPIs' flooding (CSO structures + other nodes) equals SWMM's flooding loss within 0.1 %.
    """
    k = runs[name].kpis
    c = k.continuity
    inflow = sum(
        c[key]
        for key in (
            "dry_weather_inflow",
            "wet_weather_inflow",
            "groundwater_inflow",
            "rdii_inflow",
            "external_inflow",
        )
    )
    storage = c["final_stored_volume"] - c["initial_stored_volume"]
    flooding = k.total + sum(k.other_flooding.values())
    imbalance = inflow - (storage + flooding + k.wwtp)
    tol = abs(c["continuity_error_pct"]) / 100 * inflow + 0.005 * inflow
    assert abs(imbalance) <= tol, f"{name}: imbalance {imbalance:.0f} m3 > {tol:.0f} m3"
    assert flooding == pytest.approx(c["flooding_loss"], rel=1e-3)
    assert k.wwtp == pytest.approx(c["external_outflow"], rel=1e-3)
    assert k.total == pytest.approx(k.river + k.creek)
    assert runs[name].timings["steps"] == STEPS


@pytest.mark.slow
@pytest.mark.parametrize("name", ["mpc", "ccmpc"])
def test_optimizing_controllers_beat_the_rules(runs: _Runs, name: str) -> None:
    """With a perfect forecast, MPC and CC-MPC have a lower weighted cost (2 per m3 of CSO,
    -1 per m3 to the WWTP) than no control and the base case: less CSO and more to the plant."""
    k = runs[name].kpis
    for other in ("static", "bc"):
        o = runs[other].kpis
        assert k.weighted_cost < o.weighted_cost, (name, other, k.weighted_cost, o.weighted_cost)
        assert k.total < o.total and k.wwtp > o.wwtp


@pytest.mark.slow
def test_skipping_clear_steps_does_not_change_the_result(
    network: Network, runs: _Runs, actual: InflowForecast, tmp_path: Path
) -> None:
    """MPC solves only when a tank can get near a limit (clear_ahead); solving every step
    gives the same KPIs within 0.5 % (total CSO) and 0.05 % (WWTP)."""
    from solver.controllers import make_controller

    skipping = runs["mpc"]  # the default controller (its formulation's coarse tail included)
    assert 0 < skipping.timings["solves"] < 0.8 * STEPS  # the rule does skip
    inp = write_event_copy(network.inp_path, tmp_path / "every.inp", network.event(EVENT))
    ctrl = make_controller("mpc", network, horizon=24, skip_fill=0.0)
    every = closed_loop(network, ctrl, inp, actual, actual=actual)
    assert every.timings["solves"] == STEPS
    a, b = skipping.kpis, every.kpis
    assert a.total == pytest.approx(b.total, rel=5e-3)
    assert a.wwtp == pytest.approx(b.wwtp, rel=5e-4)
    for label in b.cso:
        assert a.cso[label] == pytest.approx(b.cso[label], rel=0.02, abs=50.0), label


def test_controllers_differ(runs: _Runs) -> None:
    """Sanity: throttling moves overflow from the tanks' neighbours, the plant volume changes."""
    assert runs["bc"].kpis.cso["T2"] > runs["static"].kpis.cso["T2"]
    # P7 is upstream of every controlled tank: only backwater reaches it
    assert runs["static"].kpis.cso["P7"] == pytest.approx(runs["bc"].kpis.cso["P7"], rel=1e-4)
    assert runs["efd"].kpis.wwtp != runs["bc"].kpis.wwtp


# --------------------------------------------------------------------------------------------
# Perfect forecast


def test_perfect_forecast_volumes(network: Network, actual: InflowForecast, tmp_path: Path) -> None:
    """sum_k w_k dt against the volume SWMM counts through the inflow links (within 1 %).

    Each inflow link is the only outlet of its upstream node, so the link volume is that node's
    total inflow minus its flooding minus its final stored volume (SWMM's own node totals).
    """
    assert actual.mean.shape == (STEPS, len(network.inflows))
    assert actual.names == tuple(w.name for w in network.inflows)
    assert actual.dt == network.dt and actual.t0 == 0.0
    assert actual.meta["kind"] == "perfect" and actual.meta["event"] == EVENT
    assert (actual.std == 0).all()

    from pyswmm import Links, Nodes, Simulation

    conduits = {r[0]: r for r in read_sections(network.inp_path)["CONDUITS"]}
    outlets: dict[str, int] = {}
    for r in conduits.values():
        outlets[r[1]] = outlets.get(r[1], 0) + 1
    inp = write_event_copy(network.inp_path, tmp_path / "pf.inp", network.event(EVENT))
    through: dict[str, float] = {}
    with Simulation(str(inp)) as sim:
        sim.step_advance(int(network.dt))
        links, nodes = Links(sim), Nodes(sim)
        for name, s in StaticController(network).settings.items():
            links[name].target_setting = s
        for _ in sim:
            pass
        for w in network.inflows:
            for link in w.links:
                up = conduits[link][1]
                assert outlets[up] == 1, f"{link}: {up} has other outlets"
                node = nodes[up]
                through[link] = (
                    node.cumulative_inflow - node.statistics["flooding_volume"] - node.volume
                )
    for j, w in enumerate(network.inflows):
        volume = actual.mean[:, j].sum() * network.dt
        expected = sum(through[link] for link in w.links)
        assert volume == pytest.approx(expected, rel=0.01), w.name


def test_perfect_forecast_cache(network: Network, sim_workdir: Path, actual) -> None:
    files = list((sim_workdir / "cache").glob(f"perfect-{network.name}-{EVENT}-*.npz"))
    assert len(files) == 1
    mtime = files[0].stat().st_mtime_ns
    again = perfect_forecast(network, EVENT, sim_workdir)
    np.testing.assert_array_equal(again.mean, actual.mean)
    assert files[0].stat().st_mtime_ns == mtime  # reused, not rewritten
    assert not list((sim_workdir / "cache").glob("*.tmp*"))
    assert not list(sim_workdir.glob("*.inp")) and not list(sim_workdir.glob("*.out"))


# --------------------------------------------------------------------------------------------
# Failures, worker processes


def test_swmm_errors_carry_swmms_message(network: Network, tmp_path: Path) -> None:
    ctrl = make_controller("static", network)
    with pytest.raises(SimulationError, match="not found"):
        closed_loop(network, ctrl, tmp_path / "missing.inp", None)
    inp = write_event_copy(network.inp_path, tmp_path / "broken.inp", network.event(EVENT))
    text = inp.read_text().replace("C14              J19", "C14              JXX")
    inp.write_text(text)
    with pytest.raises(SimulationError, match="ERROR 200.*\n.*ERROR 209: undefined object JXX"):
        closed_loop(network, ctrl, inp, None)
    assert not inp.with_suffix(".out").exists()
    # the next simulation in this process still runs (pyswmm's one-simulation lock released)
    ok = write_event_copy(network.inp_path, tmp_path / "ok.inp", network.event("oct2000"))
    assert closed_loop(network, ctrl, ok, None).timings["steps"] > 0


def test_run_leaves_no_files(sim_workdir: Path, runs: _Runs) -> None:
    static = runs["static"]
    assert not [p for p in sim_workdir.iterdir() if p.suffix in (".inp", ".rpt", ".out")]
    # the stored parameters record the resolved event (Astlingen's default)
    assert static.params == RunParams(controller="static", event="oct2005").to_dict()


def test_a_worker_process_gives_the_same_result(sim_workdir: Path, runs: _Runs) -> None:
    """A run in a spawned worker process (what sweeps use) equals the same run in this one."""
    params = RunParams(event=EVENT, controller="static")
    (member,) = run_members([params], sim_workdir, workers=1)
    assert member.result is not None, member.error
    here = runs["static"]
    assert member.result.kpis.to_dict() == here.kpis.to_dict()
    assert list(member.result.traces) == list(here.traces)
    for name, values in here.traces.items():
        np.testing.assert_array_equal(member.result.traces[name], values, err_msg=name)
    assert member.result.params == params.to_dict()


@pytest.mark.slow
def test_every_fallback_is_recorded_with_its_step_and_reason(
    network: Network, actual: InflowForecast, tmp_path: Path
) -> None:
    """A controller whose solves all miss their deadline runs on the base case at those steps;
    the run says where and why."""
    from solver.controllers import MPCController

    BC_SETTINGS = network.bc_settings or {}

    ctrl = MPCController(network, chance=True, horizon=12, deadline=0.0)
    fc = synthetic(actual, bound=0.5)
    inp = write_event_copy(network.inp_path, tmp_path / "late.inp", network.event(EVENT))
    res = closed_loop(network, ctrl, inp, fc, actual=actual)
    fell = res.traces["fallback"] == 1.0
    assert fell.sum() == res.timings["fallbacks"] == res.timings["solves"] > 0
    notes = [w for w in res.warnings if w.startswith("fallback at step")]
    assert len(notes) == fell.sum()
    k = int(np.flatnonzero(fell)[0])
    assert notes[0].startswith(f"fallback at step {k} (t = {k * 300} s): fallback: the solve took")
    np.testing.assert_allclose(res.traces["setting_V2"][fell], BC_SETTINGS["V2"])
