"""One graph per ROS domain on this host: what ``uwarm launch`` claims before it starts a node.

Two graphs on one domain cross-talk over DDS: the second graph's /joint_states and /clock reach the
first graph's controller and reference, and its engage's /plant/arm reaches the first plant (tried:
docs/pool.md; on the rig it would arm the real drives for another graph's controller). So the launcher claims
each node name it starts, and the plant if it starts one, on this domain, before anything runs; a
second launch that needs any of them is refused, naming who holds it. The two parts of a split
graph (``--only`` / ``--without``) start different nodes and one plant between them, so they do not
collide.

The claims are host locks (uwarm_core.host_locks: flock, dropped when the launcher dies) in this
user's runtime directory for the domain (``profile.graph_names``). Another user's graph, or one on
another host, is not seen here: docs/pool.md says what keeps those apart (a domain each).
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path

from uwarm_core.host_locks import Claim, ResourceBusyError

from .profile import Profile, graph_names

PLANT_CLAIM = "plant"  # the claim any launch with a plant node takes: one plant per domain and host


def claim_domain(profile: Profile, environ: Mapping[str, str] = os.environ) -> list[Claim]:
    """The claims of ``profile``'s nodes on this domain; ResourceBusyError (every claim taken so far
    released) if another launch holds one, its message saying whose it is and what to do."""
    names = graph_names(environ)
    domain = names["graph"].removeprefix("d")
    where = Path(names["graph_dir"]) / "nodes"
    note = (f"uwarm launch {profile.name} (pid {os.getpid()}, run {profile.variables.get('run', '-')!r}, "
            f"since {time.strftime('%H:%M:%S')})")
    wanted = [(PLANT_CLAIM, f"the plant of ROS domain {domain}")] if any(n.plant for n in profile.nodes) else []
    wanted += [(spec.name, f"node /{spec.name} on ROS domain {domain}") for spec in profile.nodes]
    claims: list[Claim] = []
    try:
        for key, what in wanted:
            claims.append(Claim(where / f"{key}.lock", what, note))
    except ResourceBusyError as exc:
        release(claims)
        raise ResourceBusyError(
            f"{exc}. Another graph runs on ROS domain {domain} on this host, and a second one would cross-talk "
            "with it over DDS (its states, /clock and /plant/arm reach the other's nodes). Stop that one, or "
            f"give this graph a domain of its own: ROS_DOMAIN_ID=<0-101> uwarm launch {profile.name} ...") from None
    return claims


def release(claims: list[Claim]) -> None:
    for c in claims:
        c.release()
