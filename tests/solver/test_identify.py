"""solver.studies.identify: the replay of the internal model on recorded runs, and its
identification."""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import LinearModel, build_model
from solver.network import Network, load_network
from solver.studies import identify as ident


@pytest.fixture(scope="module")
def net() -> Network:
    """Astlingen with the orifice's line for every passive tank (its description's model_beta,
    the result of this identification, removed)."""
    return load_network("astlingen").with_orifice_betas()


def synthetic_record(model: LinearModel, steps: int, seed: int) -> ident.PlantRecord:
    """A run of ``model`` itself (random inflows and controls, no tank full or empty)."""
    rng = np.random.default_rng(seed)
    net, dt, nt = model.network, model.dt, model.nt
    ctrl = [net.tank_index[t.name] for t in net.controlled]
    w = rng.uniform(0.0, 0.02, (steps, model.nw))
    beta_c = np.array([t.beta for t in net.controlled])
    u = np.zeros((steps, model.nu))
    x = np.zeros(model.nx)
    x[:nt] = [0.3 * t.max_volume for t in net.tanks]
    vol, out = [x[:nt].copy()], []
    for k in range(steps):
        u[k] = beta_c * x[ctrl] * rng.uniform(0.5, 1.5, model.nu)
        q = model.outflow_x @ x + model.outflow_u @ u[k]
        out.append(q)
        x = model.step(x, u[k], np.zeros(nt), w[k])
        vol.append(x[:nt].copy())
    volume, outflow = np.array(vol), np.array(out)
    assert (volume > 0).all() and (volume < [t.max_volume for t in net.tanks]).all()
    assert np.allclose(outflow[:, ctrl], u)
    zero = np.zeros((steps, nt))
    rec = ident.PlantRecord("synthetic", dt, volume, zero, outflow, zero, outflow[:, 0], w)
    inflow = ident.model_inflow(model, rec)
    return ident.PlantRecord("synthetic", dt, volume, inflow, outflow, zero, outflow[:, 0], w)


def test_fit_beta_recovers_a_linear_reservoir(net):
    """A passive tank draining beta V with noisy outflow readings: beta back within 1 %."""
    rng = np.random.default_rng(7)
    beta, dt, n = 2.5e-4, net.dt, 2000
    inflow = np.clip(rng.gamma(0.5, 0.2, n), 0.0, None)
    v = np.zeros(n + 1)
    for k in range(n):
        v[k + 1] = (1 - dt * beta) * v[k] + dt * inflow[k]
    nt = len(net.tanks)
    volume = np.zeros((n + 1, nt))
    volume[:, 0] = v
    outflow = np.zeros((n, nt))
    outflow[:, 0] = beta * v[:n] * (1 + 0.05 * rng.standard_normal(n))
    rec = ident.PlantRecord(
        "s",
        dt,
        volume,
        np.zeros((n, nt)),
        outflow,
        np.zeros((n, nt)),
        outflow[:, 0],
        np.zeros((n, len(net.inflows))),
    )
    assert ident.fit_beta([rec], net, "T1") == pytest.approx(beta, rel=0.01)
    assert net.tank("T1").beta != pytest.approx(beta, rel=0.1)  # not the orifice's value


def test_replay_of_the_model_on_its_own_run_is_exact(net):
    """From the measured state (delay cells rebuilt from the measured outflows), the model
    predicts its own run to rounding at every horizon, open loop included."""
    model = build_model(net)
    rec = synthetic_record(model, 200, seed=3)
    for k in (1, 12, 24, 10**6):
        e = ident.tank_errors(rec, ident.replay(model, rec, k))
        assert np.abs(e["rmse"]).max() < 1e-6, k
    # a model with another beta for T5 does not
    other = build_model(ident.variant(net, {"T5": 2 * net.tank("T5").beta}))
    e = ident.tank_errors(rec, ident.replay(other, rec, 12))
    assert e["rmse"][net.tank_index["T5"]] > 1.0 and e["rmse"][net.tank_index["T2"]] < 1e-6


def test_fit_delays_recovers_the_delays_of_a_synthetic_run(net):
    """Inflows made by a model with other delays: the fit finds those delays."""
    true = {"tank:T2": 3, "tank:T5": 1, "w:w1": 0, "tank:T6": 2}
    model = build_model(ident.variant(net, None, true))
    rec = synthetic_record(model, 400, seed=5)
    found = ident.fit_delays([rec], net)
    assert {k: found[k] for k in true} == true
    assert found["tank:T3"] == net.tank("T3").delay and found["tank:T4"] == net.tank("T4").delay


def test_default_model_is_unchanged_and_model_beta_is_optional(net):
    """No identified value: the same matrices as the orifice's beta gives; a model_beta on T1
    changes exactly its decay, its outflow and the plant's flow."""
    base = build_model(net)
    same = build_model(ident.variant(net))
    for name in ("A", "Bu", "Bo", "Bw", "wwtp_x", "wwtp_u", "outflow_x", "outflow_u"):
        assert np.array_equal(getattr(base, name), getattr(same, name)), name
    t1 = net.tank("T1")
    assert t1.model_beta is None and t1.beta == t1.max_flow / t1.max_volume
    assert base.A[0, 0] == 1.0 - net.dt * t1.max_flow / t1.max_volume
    beta = 5e-4
    fitted = build_model(ident.variant(net, {"T1": beta}))
    assert fitted.A[0, 0] == pytest.approx(1.0 - net.dt * beta)
    assert fitted.wwtp_x[0] == beta and fitted.outflow_x[0, 0] == beta
    diff = np.argwhere(fitted.A != base.A)
    assert diff.tolist() == [[0, 0]]  # T1 drains to the plant: no other row sees its outflow


def _description_with(tmp_path, line: str) -> str:
    from importlib import resources

    text = (resources.files("solver.network.shipped") / "astlingen.toml").read_text(
        encoding="utf-8"
    )
    anchor = 'name = "T5"\norifice = "V5"\n'
    assert anchor in text
    path = tmp_path / "astlingen-fit.toml"
    shipped = [x for x in text.splitlines(keepends=True) if not x.startswith("model_beta =")]
    text = "".join(shipped)
    path.write_text(text.replace(anchor, anchor + line + "\n"), encoding="utf-8")
    return str(path)


def test_model_beta_in_the_description_reaches_the_model(tmp_path, net):
    fitted = load_network(_description_with(tmp_path, "model_beta = 1.2e-4"))
    assert fitted.tank("T5").beta == 1.2e-4 and fitted.tank("T1").beta == net.tank("T1").beta
    i = fitted.tank_index["T5"]
    assert build_model(fitted).A[i, i] == pytest.approx(1.0 - fitted.dt * 1.2e-4)
    with pytest.raises(ValueError, match="model_beta"):
        load_network(_description_with(tmp_path, "model_beta = -1.0"))


def test_replay_with_the_orifice_curve_follows_a_tank_draining_by_it(net):
    """A T5 draining by its real orifice curve: the replay with ``passive="orifice"`` follows
    its volume exactly, the linear beta V does not."""
    model = build_model(net)
    rec = synthetic_record(model, 150, seed=11)
    i = net.tank_index["T5"]
    t5 = net.tank("T5")
    volume, outflow = rec.volume.copy(), rec.outflow.copy()
    inflow = rec.inflow[:, i]  # T5 has no tank upstream: its inflow is w5 alone
    for k in range(rec.steps):
        v_grid = np.linspace(0.0, t5.max_volume, 401)
        q_grid = [t5.orifice.flow(1.0, t5.depth(v)) for v in v_grid]
        outflow[k, i] = np.interp(volume[k, i], v_grid, q_grid)
        volume[k + 1, i] = volume[k, i] + net.dt * (inflow[k] - outflow[k, i])
    rec = ident.PlantRecord(
        "orifice", rec.dt, volume, rec.inflow, outflow, rec.overflow, rec.wwtp, rec.w
    )
    exact = ident.tank_errors(rec, ident.replay(model, rec, 24, passive="orifice"))
    linear = ident.tank_errors(rec, ident.replay(model, rec, 24))
    assert exact["rmse"][i] < 1e-6 < 1.0 < linear["rmse"][i]


def test_t5_beta_identified_on_one_event_removes_its_bias_on_another(tmp_path, net):
    """SWMM, all outlets open: T5's beta fitted on oct2000 predicts T5's volume on
    oct2005 (held out) 12 steps ahead with a smaller bias than the orifice's beta."""
    fit = [ident.record_plant(net, "oct2000", tmp_path)]
    beta = ident.fit_beta(fit, net, "T5")
    assert 1.2 < beta / net.tank("T5").beta < 2.0  # the concave curve passes more than beta V
    held = ident.record_plant(net, "oct2005", tmp_path)
    i = net.tank_index["T5"]
    before = ident.tank_errors(held, ident.replay(build_model(net), held, 12))
    after = ident.tank_errors(
        held, ident.replay(build_model(ident.variant(net, {"T5": beta})), held, 12)
    )
    assert abs(after["bias"][i]) < 0.25 * abs(before["bias"][i])
    assert before["bias"][i] > 5.0  # the orifice's line holds T5 too full
