"""The paper's evaluation protocol on the embedded corpus (``--help`` lists the flags; the code is
:mod:`hyperlora_core.eval.run`).

    python jobs/eval.py                                   # all rows + the λ sweep
    python jobs/eval.py --prompts 16 --steps 10 --rows 1,2,6 --sweep ""       # a quick look
"""
from __future__ import annotations

from hyperlora_core.eval.run import main

if __name__ == "__main__":
    from hyperlora_core.shutdown import run_then_exit

    run_then_exit(main)
