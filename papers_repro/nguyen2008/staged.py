"""Full mode of the Nguyen 2008 reproduction as independent stages in separate processes.

``python papers_repro/nguyen2008/staged.py run STAGE DIR`` runs one stage of the full mode
(``e1_table``, ``e1_sweep``, ``e1_tdm_coarse``, ``e1_tdm_fine``, ``e1_tdm_sheet``, ``e2``, ``e2_tdm``) with the
full-mode settings of :func:`papers_repro.nguyen2008.experiments.full_settings` and pickles its
result to ``DIR/STAGE.pkl`` (with its wall and CPU time); ``... combine DIR`` judges the claims
from the pickles exactly as :func:`papers_repro.nguyen2008.run` does and writes the same
outputs (``tables.md``, ``results.json``, ``claims.json``, ``figures/``).

The stages do not depend on each other (every stage is a batch of independent members; the E1
sampling study reuses the laws-table run only when their step and horizon coincide, which they do
not in full mode), so the numbers are those of ``neuroadapt reproduce nguyen2008``; running the
stages side by side only shortens the wall time on a machine with several cores.
"""
import os
import pickle
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))  # this checkout's packages

import torch  # noqa: E402

from neuroadapt.repro import format_table  # noqa: E402
from papers_repro.nguyen2008 import claims as N  # noqa: E402
from papers_repro.nguyen2008 import experiments as X  # noqa: E402

STAGES = ("e1_table", "e1_sweep", "e1_tdm_coarse", "e1_tdm_fine", "e1_tdm_sheet", "e2", "e2_tdm")


def run_stage(stage: str, out: str) -> None:
    torch.set_num_threads(1)
    S = X.full_settings()
    w0, c0 = time.perf_counter(), time.process_time()
    if stage == "e1_table":
        res = {"linear": X.linear_margins(S, True), "e1_table": X.e1_table(S, True, True),
               "e1_ess": X.e1_steady_error(S, True)}
    elif stage == "e1_sweep":
        res = {"e1_dt": X.e1_dt_sweep(S, {"rows": []}, True)}
    elif stage == "e1_tdm_coarse":
        from dataclasses import replace
        res = {"e1_tdm": X.e1_delay_margins(replace(S, tdm_fine=None, tdm_sheet=None), True)}
    elif stage == "e1_tdm_fine":
        from dataclasses import replace
        res = {"e1_tdm_fine": X.e1_delay_margins(replace(S, tdm_coarse=None, tdm_sheet=None), True)["fine"]}
    elif stage == "e1_tdm_sheet":
        from dataclasses import replace
        res = {"e1_tdm_sheet": X.e1_delay_margins(replace(S, tdm_coarse=None, tdm_fine=None), True)["sheet"]}
    elif stage == "e2":
        res = {"e2": X.e2_responses(S, True, True)}
    elif stage == "e2_tdm":
        res = {"e2_tdm": X.e2_delay_margins(S, True, True)}
    else:
        raise SystemExit(f"unknown stage {stage!r}; stages: {', '.join(STAGES)}")
    res["_timing"] = {"wall": time.perf_counter() - w0, "cpu": time.process_time() - c0}
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, stage + ".pkl.tmp"), "wb") as f:
        pickle.dump(res, f)
    os.replace(os.path.join(out, stage + ".pkl.tmp"), os.path.join(out, stage + ".pkl"))
    print(f"{stage}: wall {res['_timing']['wall']:.0f} s, cpu {res['_timing']['cpu']:.0f} s", file=sys.stderr)


def combine(out: str) -> int:
    R = {"mode": "full"}
    timing = {}
    for st in STAGES:
        with open(os.path.join(out, st + ".pkl"), "rb") as f:
            d = pickle.load(f)
        timing[st] = d.pop("_timing")
        parts = {k: d.pop("e1_tdm_" + k) for k in ("fine", "sheet") if "e1_tdm_" + k in d}
        R.update(d)
        R.update({"_" + k: v for k, v in parts.items()})
    R["e1_tdm"]["fine"] = R.pop("_fine")
    R["e1_tdm"]["sheet"] = R.pop("_sheet")
    R["linear_limit_033"] = [R["linear"]["L_limit_tdm"][ax]["0.033"] for ax in ("roll", "pitch", "yaw")]
    claims = [N.claim1(R), N.claim2(R, False), N.claim3(R, False), N.claim4(R), N.claim5(R, False), N.claim6(R),
              N.claim7(R), N.claim8(R)]
    R["stage_timing"] = timing
    R["wall_time"] = max(t["wall"] for t in timing.values())
    N.write_outputs(R, claims, out, True)
    print(format_table(claims))
    for st, t in timing.items():
        print(f"{st}: wall {t['wall']:.0f} s, cpu {t['cpu']:.0f} s")
    return 1 if any(c.status == "FAIL" for c in claims) else 0


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "run":
        run_stage(sys.argv[2], sys.argv[3])
    elif len(sys.argv) >= 3 and sys.argv[1] == "combine":
        sys.exit(combine(sys.argv[2]))
    else:
        raise SystemExit(__doc__)
