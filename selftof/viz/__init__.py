"""Rerun playback of logs and enhanced depth (the only part of selftof that imports rerun).

`selftof.viz.view.view_log` streams a log once, in time order, into a Rerun recording (an `.rrd`
file, a spawned viewer or a served web viewer); `selftof.viz.rerun_log` holds the entity tree and
the functions that log each record; `selftof.viz.depth` the numpy helpers they use, and
`selftof.viz.encode` the image compression of what a recording stores.
"""
