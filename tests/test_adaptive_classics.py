"""The adaptive_classics reproduction in quick mode: exit code 0, the JSON contract, figures and results."""
import io
import json
import os
import time

import pytest

from neuroadapt.repro import STATUSES, reproduce

IDS = ["G1", "CL1", "CL2", "L1-1", "L1-2", "CMP"]


@pytest.mark.slow
def test_quick_reproduction_exits_zero_with_the_json_contract(tmp_path):
    buf = io.StringIO()
    tic = time.process_time()  # CPU seconds: the budget, independent of other load on a shared machine
    code = reproduce("adaptive_classics", quick=True, as_json=True, out_dir=str(tmp_path), progress=False, stream=buf)
    cpu = time.process_time() - tic
    text = buf.getvalue()
    assert code == 0, text
    obj = json.loads(text.strip().splitlines()[-1])
    assert obj["paper"] == "adaptive_classics" and obj["mode"] == "quick"
    assert [c["id"] for c in obj["claims"]] == IDS
    for c in obj["claims"]:
        assert set(c) == {"id", "claim", "paper_value", "measured", "status"}
        assert all(isinstance(v, str) for v in c.values())
        assert c["status"] in STATUSES and c["status"] != "FAIL", c
    status = {c["id"]: c["status"] for c in obj["claims"]}
    assert status["G1"] == "PASS" and status["L1-1"] == "PASS"  # the claims quick mode judges
    assert status["CL2"] == "INFO" and status["L1-2"] == "FULL ONLY"
    for f in ("cl.png", "l1.png"):
        assert os.path.getsize(tmp_path / "figures" / f) > 0
    res = json.loads((tmp_path / "results" / "adaptive_classics_quick.json").read_text())
    assert res["gains"]["rel_error_final"] < 1e-2
    assert cpu < 60, f"quick mode took {cpu:.1f} CPU s"
