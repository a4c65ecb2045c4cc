#!/usr/bin/env bash
# README command 1: set up (if needed) and run the live demo on the embedded default models.
source "$(dirname "${BASH_SOURCE[0]}")/setup_env.sh"
cd "$LSN_ROOT" && exec lsn-ros demo "$@"
