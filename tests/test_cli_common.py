"""The apps' shared plumbing: one way to read a subcommand."""
import pytest

from dbfly.cli.common import split_command


def test_split_command():
    cmds = ("train", "merge")
    assert split_command(["p", "merge", "a=1"], cmds, "p", default="train") == ("merge", ["a=1"])
    assert split_command(["p", "a=1", "-m"], cmds, "p", default="train") == ("train", ["a=1", "-m"])
    assert split_command(["p", "--cfg", "job"], cmds, "p") == (None, ["--cfg", "job"])
    with pytest.raises(SystemExit, match="unknown command 'bogus'"):
        split_command(["p", "bogus"], cmds, "p", default="train")
