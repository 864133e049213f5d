"""Where independent jobs run: local processes (default) or a Ray cluster.

Both map a top-level function over a list and return the results in order, so the same
seeds give the same results on either (each job carries its own seed)."""

from __future__ import annotations

import os
import socket
from concurrent.futures import ProcessPoolExecutor

from payloadid.errors import PayloadIDError

EXECUTORS = ("local", "ray")


class LocalExecutor:
    name = "local"

    def __init__(self, workers: int | None = None):
        if workers is not None and workers < 1:
            raise PayloadIDError(f"workers must be at least 1, got {workers}.")
        self.workers = workers

    def map(self, fn, items: list):
        """fn(item) for each item, yielded in order as they finish."""
        items = list(items)
        workers = min(self.workers or os.cpu_count() or 1, max(len(items), 1))
        if workers <= 1:
            yield from (fn(x) for x in items)
            return
        with ProcessPoolExecutor(workers) as ex:
            yield from ex.map(fn, items)

    def describe(self) -> dict:
        return {"executor": "local", "workers": self.workers or os.cpu_count()}

    def close(self) -> None:
        pass


def _answers(address: str, timeout: float = 3.0) -> bool:
    """Whether HOST:PORT (or ray://HOST:PORT) takes a TCP connection."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise PayloadIDError(f"--address {address!r} is not HOST:PORT (or ray://HOST:PORT).")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return True
    except OSError:
        return False


class RayExecutor:
    """A Ray cluster at `address` (HOST:PORT, ray://HOST:PORT or 'auto'); without one, a local
    Ray instance with `workers` CPUs, started here and shut down by close()."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None):
        try:
            import ray
        except ImportError:
            raise PayloadIDError("--executor ray needs Ray: pip install 'payloadid[cluster]'.") from None
        if address and address != "auto" and not _answers(address):
            raise PayloadIDError(f"no Ray cluster answers at {address}.")
        self.address, self.workers, self._ray = address, workers, ray
        self._started = not ray.is_initialized()
        if self._started:
            kw = {"address": address} if address else {"num_cpus": workers or os.cpu_count(),
                                                       "include_dashboard": False}
            try:
                ray.init(ignore_reinit_error=True, log_to_driver=False, configure_logging=False, **kw)
            except Exception as e:  # ray raises ConnectionError, RuntimeError, ...
                raise PayloadIDError(f"could not start or reach Ray ({address or 'local'}): {e}".rstrip(".") + ".") from None

    def map(self, fn, items: list) -> list:
        ray = self._ray
        remote = ray.remote(fn)
        return ray.get([remote.remote(x) for x in items])

    def describe(self) -> dict:
        res = self._ray.cluster_resources()
        return {"executor": "ray", "address": self.address or "local", "cpus": res.get("CPU")}

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()


def get_executor(name: str = "local", address: str | None = None, workers: int | None = None):
    if name not in EXECUTORS:
        raise PayloadIDError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}.")
    if address and name != "ray":
        raise PayloadIDError("--address is for --executor ray.")
    return LocalExecutor(workers) if name == "local" else RayExecutor(address, workers)
