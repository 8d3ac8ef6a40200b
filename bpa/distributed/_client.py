"""The Dask client every Dask entry point of the project runs on."""
from __future__ import annotations

import os


def get_client(client=None, workers: int | None = None):
    """The Dask client to run on, and the LocalCluster made for it.

    Shared by every Dask entry point of the project (Ball-Pivoting here, averaging in
    ``averaging.distributed``).

    Parameters
    ----------
    client : distributed.Client, optional
        A client to use as it is.
    workers : int, optional
        With ``client=None``: worker processes of the LocalCluster to start, one thread each
        (default: one per core).

    Returns
    -------
    client : distributed.Client
        ``client``, or a client of the new LocalCluster.
    cluster : distributed.LocalCluster or None
        The LocalCluster started here, or None when ``client`` was given; the caller closes
        the client and the cluster when done.
    """
    if client is not None:
        return client, None
    # why: distributed is an optional extra; import bpa.distributed must work without it
    from distributed import Client, LocalCluster

    n = workers if workers is not None else (os.cpu_count() or 1)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return Client(cluster), cluster
