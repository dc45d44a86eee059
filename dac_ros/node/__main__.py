"""``python -m dac_ros.node``: :func:`dac_ros.node.main`."""

from .cli import main

raise SystemExit(main())
