import sys

from depthcast.stage_server import run_through_server

# with $DEPTHCAST_STAGE_SERVER set, a running server does the work (stage_server.py)
code = run_through_server(sys.argv[1:])
if code is None:
    from depthcast.cli import main

    code = main()
sys.exit(code)
