#!/usr/bin/env bash
# README command 2: set up (if needed) and run the whole test suite.
source "$(dirname "${BASH_SOURCE[0]}")/setup_env.sh"
cd "$LSN_ROOT" && exec python -m pytest test "$@"
