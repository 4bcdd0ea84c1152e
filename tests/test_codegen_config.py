"""Vehicle configurations: the default loads; bad ones are refused in one line naming the field."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sloshgen.codegen import config

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = config.DEFAULT_CONFIG.read_text()


def test_default_vehicle():
    v = config.load()
    assert v.name == "upper_stage" and v.n == 2 and v.frame == "body"
    assert {t.name for t in v.tanks} == {"oxidizer", "fuel"}


def test_overrides_repeat_tanks_with_unique_names():
    v = config.with_overrides(config.load(), pendulums=5, frame="inertial")
    assert v.n == 5 and v.frame == "inertial"
    assert len({t.name for t in v.tanks}) == 5


BAD = [
    ("mass = 4083.0", "mass = -1.0", "body.mass: must be positive"),
    ("mass = 4083.0\n", "", "body.mass: missing"),
    ("length = 0.571", "length = 0.0", "tank[0].length: must be positive"),
    ("rest_direction = [-1.0, 0.0, 0.0]\n\n[[tank]]\nname = \"fuel\"",
     "rest_direction = [0.0, 0.0, 0.0]\n\n[[tank]]\nname = \"fuel\"", "rest_direction: must not be the zero"),
    ("[0.0, 14632.0, 0.0], [0.0, 0.0, 14632.0]", "[0.0, -14632.0, 0.0], [0.0, 0.0, 14632.0]",
     "body.inertia: not positive definite"),
    ('name = "upper_stage"', 'name = "upper-stage"', "model.name"),
    ('name = "upper_stage"', 'name = "double"', "model.name"),
    ('frame = "body"', 'frame = "rotating"', "model.frame"),
    ("bob_mass = 1550.0", "bob_mass = 1550.0\ncolour = 3", "tank[0].colour: unknown key"),
    ("mu = 3.986004418e14", "mu = [1, 2]", "gravity.mu: expected a number"),
    ('name = "fuel"', 'name = "oxidizer"', "duplicate tank name"),
    ("[model]", "[model\n", "malformed TOML"),
]


@pytest.mark.parametrize("old,new,message", BAD)
def test_bad_configuration_is_refused(tmp_path, old, new, message):
    assert old in DEFAULT
    path = tmp_path / "bad.toml"
    path.write_text(DEFAULT.replace(old, new, 1))
    with pytest.raises(config.ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        config.load(path)


def test_cli_refuses_bad_config_without_output(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(DEFAULT.replace("mass = 4083.0", "mass = -5.0"))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "sloshgen.cli", "generate", "--config", str(path),
                        "--out", str(out)], capture_output=True, text=True, env=env)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == ["sloshgen: error: body.mass: must be positive, got -5.0"]
    assert not out.exists()


def test_a_tank_error_names_the_tank_as_well_as_its_index(tmp_path):
    bad = DEFAULT.replace("length = 0.571", "length = 5000.0", 1)
    assert bad != DEFAULT
    (tmp_path / "v.toml").write_text(bad)
    with pytest.raises(config.ConfigError) as e:
        config.load(tmp_path / "v.toml")
    assert str(e.value).startswith("tank[0].length: 5000 m is outside the stated limits")
    assert str(e.value).endswith(f"(tank {config.load().tanks[0].name!r})")
