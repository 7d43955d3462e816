"""A fleet's logs: the manifest that lists them and ``pfnav batch``, which runs them all
through the same pipeline on Dask and writes one table."""
