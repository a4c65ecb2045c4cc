"""``python -m lsn_ros.checkpoint {verify,reseal} FILE...`` (= ``lsn-ros checkpoint``)."""
from lsn_ros.checkpoint.command import main

raise SystemExit(main())
