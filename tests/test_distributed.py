"""`pushjax table1 --distributed`: two processes on this machine give one process's rows.

Two `python -m pushjax table1 --distributed` processes (one CPU device each, joined by
`jax.distributed` on 127.0.0.1, Gloo collectives) split the trials; process 0's JSON
rows must equal, bit for bit, those of one process with two CPU devices: the same
global mesh of two devices, so the same program per device, and only the number of
processes differs. (The device count and `--block` change the compiled program, and so
the last bits of the times and errors, though not the counts.) The reference process
runs beside the two, so that the three share the 2 cores.

3 trials per row in `--block 2` on two devices: each device gets 3 trials of the 6,
padded to 4, in two steps, so the padding and the order of the steps' gathers are
exercised.
"""

import json
import os
import socket
import subprocess
import sys

import jax
import pytest
from _pushjax_cli import QUICK_COMPILE_ENV

from pushjax._cli import main

COMMAND = [sys.executable, "-m", "pushjax", "table1", "--contact", "frictionless"]
COMMAND += ["--trials", "3", "--block", "2", "--json"]
TIMEOUT = 900  # s, per process; about 2 minutes on 2 free cores


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    # JAX warns that proxy variables can hang jax.distributed; --devices sets the
    # device count; no compile cache (~/.cache stays as it is); EQX_ON_ERROR as the
    # `pushjax` console script sets it. The three processes compile with most of XLA's
    # optimisations off (`_pushjax_cli.QUICK_COMPILE_ENV`): nearly all of their time
    # is compiling, and they are compared with each other, all at one level.
    env = {k: v for k, v in os.environ.items() if "proxy" not in k.lower()}
    env.update(QUICK_COMPILE_ENV)
    env.update(PUSHJAX_NO_CACHE="1", EQX_ON_ERROR="nan")
    return env


def test_two_processes_give_the_rows_of_one():
    port = _free_port()
    distributed = ["--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    commands = [COMMAND + ["--devices", "2"]] + [
        COMMAND + ["--devices", "1", *distributed, "--process-id", str(i)] for i in (0, 1)
    ]
    procs = [
        subprocess.Popen(cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for cmd in commands
    ]
    try:
        outs = [p.communicate(timeout=TIMEOUT) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    one = json.loads(outs[0][0])
    two = json.loads(outs[1][0])
    assert outs[2][0] == ""  # process 1 prints nothing on stdout
    assert two["settings"]["processes"] == 2 and len(two["settings"]["devices"]) == 2
    assert len(one["settings"]["devices"]) == 2 and "processes" not in one["settings"]
    assert [r["tests"] for r in two["rows"]] == [3, 3]
    assert two["rows"] == one["rows"]  # every count and number, bit for bit (JSON floats)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--distributed", "--num-processes", "0"], "--num-processes: must be >= 1"),
        (["--distributed", "--num-processes", "2", "--process-id", "2"], "--process-id"),
        (["--distributed", "--process-id", "-1"], "--process-id: must be >= 0"),
        (["--distributed", "--coordinator", "10.0.0.1"], "--coordinator: must be HOST:PORT"),
        (["--distributed", "--coordinator", "host:99999"], "--coordinator: must be HOST:PORT"),
        (["--distributed", "--coordinator", ":1234"], "--coordinator: must be HOST:PORT"),
        (["--process-id", "0"], "--process-id: needs --distributed"),
        (["--coordinator", "127.0.0.1:1234"], "--coordinator: needs --distributed"),
    ],
)
def test_bad_distributed_flags_exit_2_before_starting(argv, message, capsys):
    assert main(["table1", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith("pushjax"), err
    assert not jax.distributed.is_initialized()


def test_initialize_distributed_checks_its_arguments():
    import pushjax

    for kwargs, message in [
        ({"num_processes": 0}, "num_processes: must be >= 1"),
        ({"num_processes": 2, "process_id": 3}, "process_id: must be in 0 .. 1"),
        ({"coordinator": "no-port"}, "coordinator: must be HOST:PORT"),
        ({"num_processes": 2.0}, "num_processes: must be an integer"),
    ]:
        with pytest.raises(pushjax.InputError, match=message):
            pushjax.initialize_distributed(**kwargs)
    assert not jax.distributed.is_initialized()
