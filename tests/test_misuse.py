"""Every misuse in docs/usage.md's table, run as written: one line, exit status 2."""

import re
import shlex
from pathlib import Path

import pytest

from jaxcollab import cli

USAGE = Path(__file__).resolve().parents[1] / "docs" / "usage.md"
ROW = re.compile(r"^\| `jaxcollab ([^`]+)` \| (?:`([^`]+)`: `([^`]*)`)? *\| `([^`]+)` \|$", re.M)
ROWS = ROW.findall(USAGE.read_text())


def test_the_table_is_read():
    section = USAGE.read_text().split("## Misuse")[1].split("\n## ")[0]
    assert len(ROWS) == section.count("\n| `jaxcollab ") >= 15


@pytest.mark.parametrize("command, name, content, message", ROWS, ids=[r[0] for r in ROWS])
def test_misuse_prints_one_line(command, name, content, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    if name:
        Path(name).write_text(content)
    with pytest.raises(SystemExit) as exit:
        cli.main(shlex.split(command))
    assert exit.value.code == 2
    err = capsys.readouterr().err
    assert err == message + "\n", err


def test_debug_shows_the_traceback(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("p.json").write_text('{"m_th": "abc"}')
    with pytest.raises(cli.UsageError, match='p.json: m_th: must be a number, got a string "abc"'):
        cli.main(["demo", "--params", "p.json", "--debug"])


def test_params_says_which_values_the_file_set(tmp_path, capsys):
    path = tmp_path / "p.json"
    jc_params = cli._params(type("Args", (), {"params": None})(), "operator", None)
    assert jc_params is None
    path.write_text('{"params": {"m_th": 0.07, "d_th": 0.3}}')
    params = cli._params(type("Args", (), {"params": path})(), "operator", None)
    assert float(params.manipulability.m_th) == pytest.approx(0.07)
    assert capsys.readouterr().out == f"params: {path} sets m_th, d_th over the 'operator' preset\n"
