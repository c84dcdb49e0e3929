"""Suite-wide set-up: the generated dialect module is compiled to bytecode once.

It is 1.8 MB of source that Python takes about a second to compile; where
PYTHONDONTWRITEBYTECODE is set nothing caches it, and every `sim serve` subprocess and CLI
run of the suite would pay that second again. compileall writes the cache regardless and
skips a module whose cache is current."""

from __future__ import annotations

import compileall

from groundstation.dialect import _generate

compileall.compile_file(str(_generate.MODULE), quiet=1)
