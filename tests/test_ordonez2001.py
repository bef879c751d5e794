"""`neuroadapt reproduce ordonez2001 --quick --json`: exit 0 and the contract's JSON shape."""
import io
import json

import pytest

from neuroadapt.repro import STATUSES, reproduce

IDS = ["F1", "F2", "F3", "S1", "S2", "S3", "S4", "M1", "M2", "R1", "R2", "R3", "R4"]


@pytest.mark.slow  # a reproduction's quick run
def test_quick_reproduction_exits_zero_with_every_sheet_claim_in_the_json():
    buf = io.StringIO()
    code = reproduce("ordonez2001", quick=True, as_json=True, progress=False, stream=buf)
    lines = buf.getvalue().strip().splitlines()
    obj = json.loads(lines[-1])
    assert code == 0, buf.getvalue()
    assert obj["paper"] == "ordonez2001" and obj["mode"] == "quick"
    claims = obj["claims"]
    assert [c["id"] for c in claims][:len(IDS)] == IDS
    for c in claims:
        assert set(c) == {"id", "claim", "paper_value", "measured", "status"}
        assert all(isinstance(v, str) for v in c.values())
        assert c["status"] in STATUSES
    status = {c["id"]: c["status"] for c in claims}
    # quick mode judges F1-F3, S1 and the shortened R1; the rest need the full runs
    assert all(status[i] == "PASS" for i in ("F1", "F2", "F3", "S1", "R1"))
    assert all(status[i] == "FULL ONLY" for i in ("S2", "S3", "S4", "M1", "M2", "R2", "R3", "R4"))
