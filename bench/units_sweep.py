"""Every pystorms network and every pyswmm test model with a storage unit, from a fresh folder,
with the real commands: ``ccmpc network init``, ``ccmpc network check`` and ``ccmpc simulate``
(static, mpc, ccmpc) on the description exactly as init drafts it (its TODOs as drafted).

Prints the table of docs/networks.md: the model's flow units, its tanks and controlled
outlets, the spill (every flooded node and overflow structure, m3) all open and with the MPCs,
the balance's residual against SWMM's continuity error, or init's refusal.

    python bench/units_sweep.py                  # all of them: about 3 minutes
    python bench/units_sweep.py --only gamma     # one
    python bench/units_sweep.py --workdir DIR    # keep the folder (descriptions, .json)
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PYSTORMS = ("alpha", "beta", "gamma", "delta", "epsilon", "theta", "zeta")
CONTROLLERS = ("static", "mpc", "ccmpc")


def _package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    assert spec is not None and spec.submodule_search_locations
    return Path(spec.submodule_search_locations[0])


def models() -> dict[str, str]:
    """name -> what ``ccmpc network init`` is given."""
    out = {n: f"pystorms:{n}" for n in PYSTORMS}
    data = _package_dir("pyswmm") / "tests" / "data"
    for inp in sorted(data.glob("*.inp")):
        text = inp.read_text(errors="replace")
        storage = re.search(r"^\[STORAGE\]\s*\n(?:;.*\n|\s*\n)*[^\[;\s]", text, re.M)
        if storage:
            out[inp.stem] = str(inp)
    return out


def ccmpc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``ccmpc ARGS`` (this interpreter's ``backend.cli``) in ``cwd``."""
    cmd = [sys.executable, "-m", "backend.cli", *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=os.environ.copy())


def flow_units(model: str) -> str:
    path = model
    if model.startswith("pystorms:"):
        path = str(_package_dir("pystorms") / "networks" / f"{model.split(':')[1]}.inp")
    m = re.search(r"^\s*FLOW_UNITS\s+(\S+)", Path(path).read_text(errors="replace"), re.M)
    return m.group(1).upper() if m else "CFS (default)"


def sweep(names: list[str], folder: Path) -> list[dict]:
    rows = []
    for name, model in models().items():
        if names and name not in names:
            continue
        t0 = time.perf_counter()
        row: dict = {"network": name, "units": flow_units(model)}
        desc = folder / f"{name}.toml"
        init = ccmpc("network", "init", model, "--out", desc.name, "--force", cwd=folder)
        row["init_rc"] = init.returncode
        if init.returncode != 0:
            errs = [ln for ln in init.stderr.splitlines() if ln.startswith("Error:")]
            row["refusal"] = "; ".join(e.removeprefix("Error: ") for e in errs[:-1] or errs)
            rows.append(row)
            print(json.dumps(row), flush=True)
            continue
        check = ccmpc("network", "check", desc.name, cwd=folder)
        row["check_rc"] = check.returncode
        row["tanks"] = len(re.findall(r"^\[\[tanks\]\]", desc.read_text(), re.M))
        m = re.search(r"controlled outlets: (.*)", init.stdout)
        row["controlled"] = m.group(1).strip() if m else "none"
        for c in CONTROLLERS:
            out = folder / f"{name}_{c}.json"
            sim = ccmpc(
                "simulate",
                "--network",
                desc.name,
                "--controller",
                c,
                "--json",
                out.name,
                cwd=folder,
            )
            if sim.returncode != 0:
                row[c] = {"error": (sim.stderr.strip().splitlines() or ["?"])[-1]}
                continue
            res = json.loads(out.read_text())
            acc = res["kpis"]["accounting"]
            row[c] = {
                "spill": acc["total_spill"],
                "residual_pct": acc["residual_pct"],
                "swmm_pct": acc["continuity_error_pct"],
                "flooding_loss": res["kpis"]["continuity"].get("flooding_loss"),
            }
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def table(rows: list[dict]) -> str:
    out = [
        "| network | units | tanks | controlled outlets | spill all open | MPC | CC-MPC "
        "| residual / SWMM's error (all open) | or: init's refusal |",
        "|:--|:--|--:|:--|--:|--:|--:|:--|:--|",
    ]
    for r in rows:
        if r.get("init_rc") != 0:
            out.append(f"| {r['network']} | {r['units']} | | | | | | | {r['refusal']} |")
            continue

        def spill(c: str, r: dict = r) -> str:
            v = r.get(c, {})
            return f"{v['spill']:,.0f}" if "spill" in v else v.get("error", "?")

        s = r.get("static", {})
        bal = f"{s['residual_pct']:.3f} / {s['swmm_pct']:.3f} %" if "residual_pct" in s else ""
        outlets = r["controlled"] if len(r["controlled"]) < 40 else r["controlled"][:37] + "..."
        out.append(
            f"| {r['network']} | {r['units']} | {r['tanks']} | {outlets} | {spill('static')} "
            f"| {spill('mpc')} | {spill('ccmpc')} | {bal} | |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", default=[])
    ap.add_argument("--workdir", type=Path)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.workdir or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        rows = sweep(args.only, folder)
    print(table(rows))


if __name__ == "__main__":
    main()
