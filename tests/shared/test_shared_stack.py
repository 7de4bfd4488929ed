"""Stack.log_tails: what a failed start shows of each process's log."""

from __future__ import annotations

from pathlib import Path

from shared.stack import Stack, StackConfig


def test_log_tails_show_the_end_of_every_log(tmp_path: Path) -> None:
    (tmp_path / "vlm.log").write_text("x" * 50 + "the last words")
    (tmp_path / "coordinator.log").write_text("started\n")
    tails = Stack(StackConfig(log_dir=tmp_path)).log_tails(chars=14)
    assert tails == "--- coordinator.log\nstarted\n\n--- vlm.log\nthe last words"


def test_log_tails_without_a_log_dir_say_where_the_logs_went() -> None:
    assert "terminal" in Stack(StackConfig()).log_tails()
