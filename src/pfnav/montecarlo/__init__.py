"""Monte Carlo studies: the named scenarios (``--scenario``) and every filter over seeded
simulations of one (``pfnav compare``), serial or on Dask."""
