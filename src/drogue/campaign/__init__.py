"""Campaign scale: many films, many Monte Carlo batches, many blind cases, on one machine
or on a Dask distributed cluster.

Its tasks run by :mod:`drogue.engine` (here, in local processes or on a cluster, results in
order, failures named: low in the layers, since the simulator's Monte Carlo uses it too).
Modules: :mod:`~drogue.campaign.tasks` (one film
tracked; paths as local files or fsspec URLs), :mod:`~drogue.campaign.progress` (one bar
over the campaign), :mod:`~drogue.campaign.summary` (every film of an output folder in
one table, as CSV and an HTML index).
"""
