"""REST routers, one per resource; :mod:`server.routers.deps` holds what they share."""
