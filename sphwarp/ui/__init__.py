"""The user interface: the `sphwarp` command (cli.py, dispersion_cli.py, argtypes.py, progress.py),
the browser viewers (viewer.py: live.py and replay.py over display.py) and the movie renderer
(render.py); colors.py holds the colour map the viewers and the renderer share."""
