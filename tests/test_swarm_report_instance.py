"""A swarm report says which instance it belongs to, and holds it: render and check need
no guess at the seed."""
from __future__ import annotations

import json

from gcbha.main import main
from gcbha.scenarios.formats import fingerprint, load_instance


def test_report_holds_its_instance_and_save_instance_writes_the_same(tmp_path, capsys):
    report, inst = tmp_path / "r.json", tmp_path / "i.json"
    code = main(["swarm", "--agents", "4", "--tasks", "4", "--seed", "3", "--quiet",
                 "--report", str(report), "--save-instance", str(inst)])
    assert code == 0, capsys.readouterr().err
    doc = json.loads(report.read_text())
    saved = load_instance(inst)
    assert doc["made_for"]["fingerprint"] == fingerprint(saved)
    assert doc["made_for"]["generator"]["seed"] == 3
    assert doc["instance"]["fingerprint"] == fingerprint(saved)


def test_render_takes_the_instance_from_the_report(tmp_path, capsys):
    report, out = tmp_path / "r.json", tmp_path / "routes.png"
    assert main(["swarm", "--agents", "4", "--tasks", "4", "--quiet",
                 "--report", str(report)]) == 0
    assert main(["render", str(report), "-o", str(out)]) == 0, capsys.readouterr().err
    assert out.stat().st_size > 0
    other = tmp_path / "other.json"
    assert main(["instance", "--seed", "9", "--agents", "4", "--tasks", "4",
                 "-o", str(other)]) == 0
    capsys.readouterr()
    assert main(["render", str(report), "--instance", str(other), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
