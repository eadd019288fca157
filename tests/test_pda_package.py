"""The pda_net package namespace: public names imported on first use."""

import importlib
import subprocess
import sys

import pytest

import pda_net


def test_every_public_name_resolves_to_its_submodule_object():
    for name in pda_net.__all__:
        module = importlib.import_module(f"pda_net.{pda_net._OWNER[name]}")
        assert getattr(pda_net, name) is getattr(module, name), name
    assert set(pda_net.__all__) <= set(dir(pda_net))


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="module 'pda_net' has no attribute 'nope'"):
        pda_net.nope  # noqa: B018


def test_the_command_line_parser_does_not_load_the_simulator():
    # pda-net builds every subcommand's parser; `pda-net plan` must not pay for sim (scipy
    # optimize, the arm and bioreactor models) at start-up
    code = (
        "import sys, pda_net.cli\n"
        "pda_net.cli.build_parser()\n"
        "print(sorted(m for m in ('sim', 'pda_net._geometry', 'scipy.optimize') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"
