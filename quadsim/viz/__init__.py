"""rerun: recordings (.rrd), live streams, the vehicle's drawing, the layout, and replay."""
