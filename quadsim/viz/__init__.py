"""rerun: recordings (.rrd), live streams, the vehicle's drawing, the layout, and replay (reading a
recording back; the ``replay`` command is :mod:`quadsim.cli.replay`)."""
