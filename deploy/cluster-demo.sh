#!/usr/bin/env bash
# The recording in deploy/README.md: deploy/cluster.toml brought up, a sweep submitted, then the team
# leader and the society leader stopped, the scouts scaled up and down and the stopped replicas started
# again while the sweep runs, a replica with restart = "always" killed, another restarted; the sweep must
# finish; `down` from a second shell leaves no process.
#
#   bash deploy/cluster-demo.sh            (from the project root, after `make install`)
#
# Exit status 0 only if the sweep was done and no process of the cluster is left.
set -uo pipefail
cd "$(dirname "$0")/.."
HWROM=${HWROM:-.venv/bin/hwrom}
F=deploy/cluster.toml
say() { printf '$ %s\n' "$*"; "$@"; }
role_of() {  # the first replica whose role starts with $1
  "$HWROM" cluster ps -f "$F" --json | python3 -c '
import json, sys
want = sys.argv[1]
for r in json.load(sys.stdin)["replicas"]:
    if (r.get("role") or "").startswith(want) and r["service"] not in ("router", "world"):
        print(r["name"]); break' "$1"
}

say "$HWROM" cluster up -f "$F" -d || exit 1
sweep=(task submit --society demo --id area --kind sweep -p x0=1 -p y0=1 -p x1=19 -p y1=13 -p lane_m=3
       -p max_area_alone=40 -p split=4 --wait --timeout-s 240)
printf '$ %s &\n' "$HWROM ${sweep[*]}"
"$HWROM" "${sweep[@]}" > /tmp/cluster-demo-sweep.out 2>&1 &
submit=$!
sleep 8
say "$HWROM" cluster ps -f "$F"
leader=$(role_of "team leader"); say "$HWROM" cluster stop "$leader" -f "$F"
sleep 2
society=$(role_of "society leader"); say "$HWROM" cluster stop "$society" -f "$F"
sleep 3
say "$HWROM" cluster scale scouts=5 -f "$F"
sleep 10
say "$HWROM" cluster start "$leader" -f "$F"
say "$HWROM" cluster start "$society" -f "$F"
sleep 5
say "$HWROM" cluster scale scouts=3 -f "$F"
mover=$("$HWROM" cluster ps -f "$F" --json | python3 -c '
import json, sys
print(next(r["pid"] for r in json.load(sys.stdin)["replicas"] if r["name"] == "movers-2"))')
say kill -9 "$mover"   # movers-2 has restart = "always"
sleep 3
say "$HWROM" cluster restart movers-1 -f "$F"
say "$HWROM" cluster ps -f "$F"
wait "$submit"; rc=$?
printf '$ # the sweep submitted at the start (exit %d):\n' "$rc"
cat /tmp/cluster-demo-sweep.out
say "$HWROM" cluster logs supervisor --file "$F"
printf '$ timeout 3 %s cluster logs --follow world --file %s | tail -4\n' "$HWROM" "$F"
timeout 3 "$HWROM" cluster logs --follow world --file "$F" | tail -4
pids=$("$HWROM" cluster ps -f "$F" --json | python3 -c '
import json, sys
s = json.load(sys.stdin)
print(" ".join(str(p) for p in [s["supervisor"]["pid"]] + [r["pid"] for r in s["replicas"]] if p))')
bash -c "$HWROM cluster down -f $F" && printf '(down ran in a second shell)\n'
say ps -o pid,stat,cmd -p "${pids// /,}"
left=$?
say "$HWROM" cluster ps -f "$F"
[ "$rc" -eq 0 ] && [ "$left" -ne 0 ]
