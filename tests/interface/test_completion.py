"""`sphwarp completion bash`: generated from the parser, it completes commands, subcommands,
options and scene names in a real bash."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from sphwarp.ui.cli import build_parser, main
from sphwarp.ui.completion import _options, _subparsers


def _script(capsys) -> str:
    assert main(["completion", "bash"]) == 0
    return capsys.readouterr().out


def test_script_names_every_command_and_option(capsys):
    script = _script(capsys)
    parser = build_parser()
    for name, sp in _subparsers(parser).items():
        assert f"{name})" in script
        for opt in _options(sp):
            assert opt in script, (name, opt)


@pytest.mark.skipif(shutil.which("bash") is None, reason="no bash")
@pytest.mark.parametrize(
    ("words", "expect", "absent"),
    [
        (["sphwarp", "ru"], "run", "--set"),
        (["sphwarp", "run", "--dr"], "--dry-run", "run"),
        (["sphwarp", "run", "di"], "disk", "--dry-run"),
        (["sphwarp", "bench", "sc"], "scenes", "speed"),
        (["sphwarp", "bench", "speed", "--ca"], "--cases", "speed"),
        (["sphwarp", "dispersion", "curve", "--br"], "--branch", "critical"),
    ],
)
def test_bash_completes(tmp_path, capsys, words, expect, absent):
    path = tmp_path / "sphwarp.bash"
    path.write_text(_script(capsys))
    cword = len(words) - 1
    line = " ".join(f"'{w}'" for w in words)
    cmd = f"source {path}; cd {tmp_path}; COMP_WORDS=({line}); COMP_CWORD={cword}; _sphwarp; "
    cmd += 'printf "%s\\n" "${COMPREPLY[@]}"'
    out = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    got = out.stdout.split()
    assert expect in got and absent not in got, got
