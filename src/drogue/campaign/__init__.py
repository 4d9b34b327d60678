"""Campaign scale: many films, many Monte Carlo batches, many blind cases, on one machine
or on a Dask distributed cluster.

Modules: :mod:`~drogue.campaign.engine` (the tasks run here, in local processes or on a
cluster, results in order, failures named), :mod:`~drogue.campaign.tasks` (one film
tracked; paths as local files or fsspec URLs), :mod:`~drogue.campaign.progress` (one bar
over the campaign), :mod:`~drogue.campaign.summary` (every film of an output folder in
one table, as CSV and an HTML index).
"""
