"""``mapf-env ros2 ...`` parses and prints help without the ros2 extra; without it a node command
exits 2 naming the extra."""

from __future__ import annotations

import importlib.util

import pytest

from mapf_env.cli import main

HAS_EXTRA = importlib.util.find_spec("cyclonedds") is not None


@pytest.mark.parametrize("command", [[], ["planner"], ["sim"], ["controller"], ["config"]])
def test_ros2_cli__help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["ros2", *command, "--help"])
    assert exc.value.code == 0
    assert "usage: mapf-env ros2" in capsys.readouterr().out


def test_run__has_the_rosbag_option(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "--rosbag" in capsys.readouterr().out


@pytest.mark.skipif(HAS_EXTRA, reason="the ros2 extra is installed")
def test_ros2_cli__without_the_extra_names_it(capsys):
    assert main(["ros2", "planner", "--no-warmup"]) == 2
    assert "mapf_env[ros2]" in capsys.readouterr().err


@pytest.mark.skipif(not HAS_EXTRA, reason="needs the ros2 extra")
def test_ros2_cli__config_is_loopback_only(capsys):
    assert main(["ros2", "config"]) == 0
    xml = capsys.readouterr().out
    assert 'address="127.0.0.1"' in xml and '<Peer address="127.0.0.1"/>' in xml
    assert main(["ros2", "config", "--interface", "eth0"]) == 0
    assert 'name="eth0"' in capsys.readouterr().out
