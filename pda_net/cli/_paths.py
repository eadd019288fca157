"""The output options of every subcommand, checked before any work starts.

One rule for all of them: an output FILE (``--out model.npz``, ``--json FILE``, ``--output
FILE``) must not be a directory, and its folder must exist (nothing is created for it); a
figure FOLDER (``reproduce --out``, ``evaluate --out``) must not be an existing file, and if
it does not exist yet it is created, but only as the last component: its parent must exist.
A file may also lie in the figure folder the same command creates (``pda-net reproduce all
--out out --json out/section3.json`` on a fresh checkout). The errors name the option and
are ``ValueError``/``FileNotFoundError``, which :func:`pda_net.cli.main` reports in one line.
"""

from __future__ import annotations

import os

#: the help text's note on output files and figure folders
FILE_RULE = "its folder must exist"
FOLDER_RULE = "created if missing, but its parent folder must exist"


def check_output_file(path, option, *, stdout=False, created_folders=()):
    """Refuse an output file that cannot be written, before the work that fills it.

    Parameters
    ----------
    path : str
        The option's value.
    option : str
        The option's name for the message, e.g. ``"--json"``.
    stdout : bool, default False
        Whether ``-`` means standard output (then it is accepted as is).
    created_folders : sequence of str
        Folders the command creates before writing ``path`` (its figure folder), accepted
        as ``path``'s folder although they do not exist yet.
    """
    if stdout and path == "-":
        return
    if os.path.isdir(path):
        raise ValueError(f"{option}: {path} is a directory, not a file")
    _check_parent(path, option, created_folders)


def check_output_folder(path, option):
    """Refuse a figure folder that is a file, or whose parent folder does not exist."""
    if os.path.isdir(path):
        return
    if os.path.exists(path):
        raise ValueError(f"{option}: {path} exists and is not a directory")
    _check_parent(path, option, ())


def _check_parent(path, option, created_folders):
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(parent) or parent in {os.path.abspath(f) for f in created_folders}:
        return
    if os.path.exists(parent):
        raise ValueError(f"{option}: {os.path.dirname(path) or parent} is not a directory")
    raise FileNotFoundError(f"{option}: directory of {path} does not exist")
