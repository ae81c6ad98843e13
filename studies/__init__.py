"""Study scripts that regenerate the paper's tables and figures (run from the repository: python -m studies.X).

Importing this package first makes Ctrl-C and SIGTERM end a study cleanly (exit 130,
one line, no half-written file), even while its modules are still being imported.
"""

from rprs.util.runtime import exit_on_interrupt_hook, install_interrupt_handlers, one_line_warnings

install_interrupt_handlers()
exit_on_interrupt_hook()
one_line_warnings("study")
