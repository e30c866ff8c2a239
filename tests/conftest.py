"""The test session leaves nothing behind: not in the temp folder, not in the home
folder, not in the clone (``git status`` stays clean).

Tests that write use pytest's ``tmp_path``. What the libraries write on their own,
unasked, goes to one scratch folder of the session (``bicycle-env-tests-*`` in the
temp folder), set here before any test module imports them, and inherited by the
subprocesses the tests start:

* the temp folder of every process the tests start (``TMPDIR``), so that a temporary
  file nobody removes (a page's code block's, a library's) goes too;
* pytest's own base temp folder (``--basetemp``, unless one is given): ``tmp_path``
  lives there, not in ``pytest-of-<user>``;
* hypothesis's storage folder (its constants and unicode caches, which it writes to
  ``.hypothesis/`` in the working directory even without an example database);
* stable-baselines3's default logger folder (``SB3_LOGDIR``: an empty
  ``SB3-<date>`` folder in the temp folder per ``learn`` otherwise);
* torch inductor's cache (``TORCHINDUCTOR_CACHE_DIR``: ``torchinductor_<user>`` in the
  temp folder otherwise, made by importing TorchRL);
* matplotlib's config and font cache (``MPLCONFIGDIR``, unless set: ``~/.cache`` or
  ``~/.config`` otherwise).

The folder is removed when the session ends with every test passed, and kept (its
path printed) when one failed, as pytest keeps a failed test's ``tmp_path``. Under
pytest-xdist (the README's test command runs a worker per core) each worker loads
this file too and makes a scratch folder of its own beside the session's, in the
temp folder the command started with, which it removes or keeps the same way.

Hypothesis runs with the ``bicycle-env`` profile: no example database, so a run never
replays a failure found on another machine (every CI run tests the same examples).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

#: The temp folder that the test command was started with: a pytest-xdist worker
#: inherits the TMPDIR set below, and makes its scratch folder beside the session's,
#: not inside it (a socket's path there would be too long; see below).
OUTER_TMPDIR_VARIABLE = "BICYCLE_ENV_TESTS_OUTER_TMPDIR"
if os.environ.get("PYTEST_XDIST_WORKER"):
    _outer_tmpdir = os.environ.get(OUTER_TMPDIR_VARIABLE)
else:
    _outer_tmpdir = None
    os.environ[OUTER_TMPDIR_VARIABLE] = tempfile.gettempdir()
SCRATCH = Path(tempfile.mkdtemp(prefix="bicycle-env-tests-", dir=_outer_tmpdir))

# The temp folder of the processes the tests start (the pages' code blocks, the
# commands, worker processes): the scratch folder itself, which keeps the paths of
# the sockets multiprocessing makes there short (108 bytes at most). This process
# keeps its own (tempfile.gettempdir() is fixed by now): multiprocessing removes its
# pymp-* folder there at exit, after the scratch folder has gone.
os.environ["TMPDIR"] = str(SCRATCH)
os.environ["SB3_LOGDIR"] = str(SCRATCH / "sb3")
os.environ["TORCHINDUCTOR_CACHE_DIR"] = str(SCRATCH / "torchinductor")
os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = str(SCRATCH / "hypothesis")
os.environ.setdefault("MPLCONFIGDIR", str(SCRATCH / "matplotlib"))

try:  # the RLlib venv of .ci/run runs tests/test_rllib.py without hypothesis
    from hypothesis import settings
    from hypothesis.configuration import set_hypothesis_home_dir
except ImportError:
    pass
else:
    set_hypothesis_home_dir(SCRATCH / "hypothesis")
    settings.register_profile("bicycle-env", database=None)
    settings.load_profile("bicycle-env")

_given_basetemp = False
_passed = False


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config):
    # Before pytest's tmpdir plugin reads the option (its pytest_configure).
    global _given_basetemp
    _given_basetemp = config.option.basetemp is not None
    if not _given_basetemp:
        config.option.basetemp = str(SCRATCH / "pytest")


def pytest_sessionfinish(session, exitstatus):
    global _passed
    _passed = exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if _passed:
        shutil.rmtree(SCRATCH, ignore_errors=True)
    else:
        print(f"\nbicycle-env tests: kept {SCRATCH} (pytest's tmp_path folders and the libraries' files) "
              "for a look at the failure", file=sys.stderr)
