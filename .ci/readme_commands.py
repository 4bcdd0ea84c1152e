"""Print the README's set-up commands, exactly as written: the first two ```sh blocks.

The first is the front door (install, verify, generate, simulate), the second the test command.
``.ci/run`` runs both as printed, so a README command that does not work cannot land.
"""

import re
import sys
from pathlib import Path


def commands(readme: str) -> list[str]:
    blocks = re.findall(r"^```sh\n(.*?)^```", readme, flags=re.S | re.M)
    return [b.strip() for b in blocks[:2]]


if __name__ == "__main__":
    text = Path(__file__).resolve().parents[1].joinpath("README.md").read_text(encoding="utf-8")
    cmds = commands(text)
    which = int(sys.argv[1]) if len(sys.argv) > 1 else 0
    if len(cmds) < 2 or "\n" in cmds[which]:
        sys.exit("README.md: expected two one-line ```sh blocks (set-up, test) at the top")
    print(cmds[which])
