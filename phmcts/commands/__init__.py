"""The command line: the parser and entry point (:mod:`.cli`), each verb's module
(``*_cmds``: predict, plan, simulate, groups, bench-env), the demo and what every loop
command reports (:mod:`.loop_report`). See docs/cli.md."""

from .. import _lazy_api

__getattr__, __all__ = _lazy_api(__name__, {
    "main": "cli", "build_parser": "cli", "UsageError": "cli", "matplotlib_home": "cli",
})
