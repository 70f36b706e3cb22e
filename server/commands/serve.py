"""``quadsat serve``: the REST API, the web page and the viser live view, served by uvicorn."""
from __future__ import annotations

import argparse
import sys
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="Serve the REST API, the web page and the live 3D view.",
                       description="Every option can also be set by its QUADSAT_* environment variable "
                                   "(e.g. QUADSAT_API_TOKEN); options given here win.")
    p.add_argument("--host", help="Address to listen on (default 127.0.0.1; QUADSAT_HOST).")
    p.add_argument("--port", type=int, help="API port (default 8000; QUADSAT_PORT).")
    p.add_argument("--viser-port", type=int, help="Live-view port (default 8080; QUADSAT_VISER_PORT).")
    p.add_argument("--no-live-view", dest="live_view", action="store_false", default=None,
                   help="Do not start the viser live view.")
    p.add_argument("--token", dest="api_token",
                   help="API token (prefer QUADSAT_API_TOKEN: arguments are visible to other local users).")
    p.add_argument("--insecure", action="store_true", default=None,
                   help="Allow a non-loopback --host without an API token.")
    p.add_argument("--data-dir", help="Folder of the default SQLite database (QUADSAT_DATA_DIR).")
    p.add_argument("--database-url", help="SQLAlchemy database URL (QUADSAT_DATABASE_URL).")
    p.add_argument("--executor", choices=("local", "dask"), help="Batch executor (QUADSAT_EXECUTOR).")
    p.add_argument("--dask-scheduler", dest="dask_scheduler_address",
                   help="Dask scheduler address, e.g. tcp://10.0.0.5:8786 (QUADSAT_DASK_SCHEDULER_ADDRESS).")
    p.add_argument("--workers", type=int, help="Local pool processes (QUADSAT_WORKERS).")
    p.add_argument("--allowed-hosts", dest="allowed_hosts",
                   help="Host names the server answers, comma-separated (default loopback names; "
                        "QUADSAT_ALLOWED_HOSTS). Name the machine here when serving other machines.")
    p.add_argument("--viser-host", help="Address of the live view (default 127.0.0.1; QUADSAT_VISER_HOST).")
    p.add_argument("--max-memory-mb", type=float,
                   help="Largest estimated memory of one run or batch chunk (MiB; QUADSAT_MAX_MEMORY_MB).")
    p.add_argument("--max-stored-runs", type=int,
                   help="Keep at most this many runs and batches, oldest pruned first (QUADSAT_MAX_STORED_RUNS).")
    p.add_argument("--max-stored-mb", type=float,
                   help="Keep stored series and members under this size (MiB; QUADSAT_MAX_STORED_MB).")
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    p.set_defaults(func=run)


OPTIONS = ("host", "port", "viser_port", "live_view", "api_token", "insecure", "data_dir", "database_url",
           "executor", "dask_scheduler_address", "workers", "allowed_hosts", "viser_host", "max_memory_mb",
           "max_stored_runs", "max_stored_mb")


KEEP_ALIVE_S = 30


def settings_from_args(args: argparse.Namespace):
    """Settings from the environment, overridden by the options given on the command line."""
    from server.settings import Settings

    overrides: dict[str, Any] = {k: getattr(args, k) for k in OPTIONS if getattr(args, k, None) is not None}
    return Settings(**overrides)


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from server.commands.common import report_bad_input
    from server.settings import InsecureBindError

    try:
        settings = settings_from_args(args)
        settings.check_exposure()
    except ValidationError as exc:
        return report_bad_input(exc)
    except InsecureBindError as exc:
        print(f"refusing to start: {exc}", file=sys.stderr)
        return 2

    import logging

    import uvicorn

    from server.app import create_app

    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    app = create_app(settings)
    shown = f"[{settings.host}]" if ":" in settings.host else settings.host
    print(f"quadsat: API and web page on http://{shown}:{settings.port}/ (docs at /docs); "
          f"database {settings.resolved_database_url}", file=sys.stderr, flush=True)
    if settings.host.strip("[]") in ("0.0.0.0", "::") and "*" not in settings.allowed_hosts:
        print(f"quadsat: answering only Host names {', '.join(settings.trusted_hosts)}; add the names clients use "
              "with --allowed-hosts (QUADSAT_ALLOWED_HOSTS)", file=sys.stderr, flush=True)
    # Keep-alive longer than uvicorn's 5 s: under load a client reusing a connection the server has just
    # timed out gets a transport error (bench/bench_load.py saw a few with 50 clients).
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=args.log_level, proxy_headers=False,
                timeout_keep_alive=KEEP_ALIVE_S)
    return 0
