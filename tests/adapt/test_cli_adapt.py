"""promod adapt's user errors: one line on stderr, exit code 2, before any lap is driven."""

from typer.testing import CliRunner

from promod.cli import app


def test_target_and_demos_together_is_one_line_error(tmp_path):
    (tmp_path / "t.npz").write_bytes(b"")
    args = [
        "adapt",
        "halvorsund",
        "--target",
        str(tmp_path / "t.npz"),
        "--demos",
        str(tmp_path),
        "--iterations",
        "1",
        "--out",
        str(tmp_path / "o"),
        "--json",
    ]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 2
    assert "either --target or --demos" in res.stderr and res.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_a_broken_target_file_is_one_line_error(tmp_path):
    (tmp_path / "t.npz").write_bytes(b"not a target")
    res = CliRunner().invoke(
        app,
        [
            "adapt",
            "halvorsund",
            "--target",
            str(tmp_path / "t.npz"),
            "--iterations",
            "1",
            "--out",
            str(tmp_path / "o"),
            "--json",
        ],
    )
    assert res.exit_code == 2 and "target-trajectory" in res.stderr and res.stderr.count("\n") == 1
