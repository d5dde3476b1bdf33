"""The closed loop compiled (ocp/problems/closed_loop_compiled.py: a step function marched by mapaccum, C)
against the unrolled chain it replaces (ocp/problems/closed_loop_chain.py: simulate as one SX expression, the
virtual machine), on one study cell: 400 km, L = 31200 m, 200 samples at the 1-sigma errors, the study's
grid (216 control steps per phase).  CPU time (time.process_time) of the build (the compiled one: from a
warm disk cache, ocp.jit) and of the evaluation, per controller, and the largest difference of their
entry angles.  The NMPC: the compiled real-time iteration (nmpc_rti) on the 200 samples against its own
Python march (closed_loop_chain.march: the same functions called step by step) and the Ipopt NMPC (nmpc),
both on the first 3 samples, CPU per sample.

Run: python benchmarks/bench_closed_loop.py
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.scenario import Scenario  # noqa: E402
from ocp.problems import closed_loop_chain as cl  # noqa: E402
from ocp.problems import closed_loop_compiled as cc  # noqa: E402
from ocp.problems import closed_loop_nominal as cln  # noqa: E402
from ocp.problems.controllers import Actuator, Sensors  # noqa: E402
from ocp.problems.monte_carlo import Dispersions, sample  # noqa: E402
from studies import closed_loop as study  # noqa: E402


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args()  # --help says what it times
    nom = study._nominal(tuple(sorted(Scenario().to_dict().items())), 400.0, 31200.0)
    d = sample(200, study.SEED, 3, Dispersions())
    s = cln.sensor_noise(200, study.SEED, 3, Sensors(), nom)
    print(f"load average {os.getloadavg()[0]:.2f}; 200 samples, {nom.steps} steps per phase")
    for name in ("open_loop", "tracking"):
        t0 = time.process_time()
        ctrl = cl.controller(name, nom)
        chain = cl.chain(nom, ctrl, Actuator())
        t1 = time.process_time()
        old = cl.evaluate(nom, ctrl, Actuator(), d, s, chain)
        t2 = time.process_time()
        cc.function(nom, name, Actuator())
        t3 = time.process_time()
        new = cc.evaluate(nom, name, Actuator(), d, s)
        t4 = time.process_time()
        diff = np.nanmax(np.abs(new["entry_angle_deg"] - old["entry_angle_deg"]))
        print(f"{name}: unrolled build {t1 - t0:.2f} s + evaluate {t2 - t1:.2f} s; compiled build "
              f"{t3 - t2:.2f} s + evaluate {t4 - t3:.2f} s; ratio {(t2 - t0) / (t4 - t2):.1f}; "
              f"entry angles differ by {diff:.1e} deg")

    cc.function(nom, "nmpc_rti", Actuator())
    t0 = time.process_time()
    new = cc.evaluate(nom, "nmpc_rti", Actuator(), d, s)
    compiled = (time.process_time() - t0) / d.shape[0]
    marched = {}
    for name in ("nmpc_rti", "nmpc"):
        t0 = time.process_time()
        rows = [cl.march(nom, cl.controller(name, nom), Actuator(), d[i], s[i]) for i in range(3)]
        marched[name] = ((time.process_time() - t0) / 3, np.array([r["entry_angle_deg"] for r in rows]))
    diff = np.max(np.abs(marched["nmpc_rti"][1] - new["entry_angle_deg"][:3]))
    failed, solves = int(new["failed_solves"].sum()), int(new["solves"].sum())
    own, ipopt = marched["nmpc_rti"][0], marched["nmpc"][0]
    print(f"nmpc_rti compiled {compiled:.4f} s a sample ({failed} failed re-plans of {solves}); its Python "
          f"march {own:.3f} s a sample (entry angles differ by {diff:.1e} deg); the Ipopt NMPC {ipopt:.3f} s "
          f"a sample; ratios {own / compiled:.1f}, {ipopt / compiled:.1f}")

if __name__ == "__main__":
    main()
