#!/usr/bin/env sh
# Prints a command that runs the wanted Python minor version (default 3.13).
# Tries the plain name first, then a pyenv-installed version of that minor release.
want="${1:-3.13}"
if command -v "python$want" >/dev/null 2>&1 && "python$want" -c "import sys" >/dev/null 2>&1; then
  echo "python$want"; exit 0
fi
if command -v pyenv >/dev/null 2>&1; then
  ver=$(pyenv versions --bare 2>/dev/null | grep -E "^${want}(\.[0-9]+)?$" | sort -t. -k3 -n | tail -n 1)
  if [ -n "$ver" ]; then
    echo "env PYENV_VERSION=$ver python$want"; exit 0
  fi
fi
echo "No Python $want found: install it, or run make with PYTHON=/path/to/python$want" >&2
exit 1
