"""Scale-out: long flights in segments and many flights on a Dask cluster."""
