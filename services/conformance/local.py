"""Run a stage alone on a loopback router and check it (for the recording tool and the tests)."""

from __future__ import annotations

import contextlib
import pathlib
import socket
import time
from collections.abc import Iterator, Sequence

from ..core.errors import ConfigError
from ..mesh.procs import Mesh, free_port
from ..mesh.settings import ZenohOptions
from . import driver
from .cli import stage_settings
from .recording import Recording


@contextlib.contextmanager
def alone(stage: str, rec: Recording, log_dir: str | pathlib.Path, *, command: Sequence[str] | None = None,
          overrides: Sequence[str] = ()) -> Iterator[tuple[Mesh, str]]:
    """A router on a free loopback port and ``stage`` (ours with the recording's settings, or
    ``command``, given ``--connect ENDPOINT``); yields the mesh and the endpoint, stops both after."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    name = stage
    mesh = Mesh(endpoint, pathlib.Path(log_dir), overrides={name: [*stage_settings(stage, rec), *overrides]},
                commands={name: list(command)} if command else {})
    with mesh:
        mesh.start(["router", name])
        yield mesh, endpoint


def check_alone(stage: str, rec: Recording, log_dir: str | pathlib.Path, opts: driver.Options | None = None, *,
                command: Sequence[str] | None = None, overrides: Sequence[str] = (),
                make_reference: bool = False) -> driver.Result:
    """Start ``stage`` alone (see :func:`alone`), run the checks on it, stop it."""
    with alone(stage, rec, log_dir, command=command, overrides=overrides) as (mesh, endpoint):
        wait_listening(endpoint, 60.0, mesh)
        # a client: one path to the stage, so inputs keep their order (see cli.session_config)
        conf = ZenohOptions(mode="client", connect=(endpoint,)).config_object()
        return driver.run(stage, rec, conf, opts, make_reference=make_reference)


def wait_listening(endpoint: str, timeout: float, mesh: Mesh | None = None) -> None:
    """Until the router's TCP endpoint accepts connections (a client session needs it up)."""
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    end = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=1.0):
                return
        except OSError:
            if time.monotonic() > end:
                tail = mesh.tail("router") if mesh else ""
                raise ConfigError(f"no router listening on {endpoint} after {timeout:.0f} s\n{tail}") from None
            time.sleep(0.1)
