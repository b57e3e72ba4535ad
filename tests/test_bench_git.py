"""The benchmark's record of the code it timed (tests/bench is not collected; its helpers are tested here)."""

import subprocess

from tests.bench.run import _git


def test_bench_names_the_modified_sre_files_whole(tmp_path):
    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "sre").mkdir()
    for name in ("layers.py", "report.py"):
        (tmp_path / "sre" / name).write_text("x = 1\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "start")
    for name in ("layers.py", "report.py"):
        (tmp_path / "sre" / name).write_text("x = 2\n")      # ' M sre/...': the porcelain line starts with a space
    (tmp_path / "sre" / "new.py").write_text("y = 1\n")
    assert sorted(_git(tmp_path)["sre_changes"]) == ["sre/layers.py", "sre/new.py", "sre/report.py"]
