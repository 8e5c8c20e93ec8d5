"""merge.py A.jsonl B-subset.jsonl SELECTED.txt VALIDATION.txt MARKDIR FAMILY OUT.jsonl:
B = A's rows with the selected seeds' rows replaced by B's (the other seeds cannot have called
the livelock breaker: identical by construction); checks the validation seeds' outcomes."""
import json, os, sys
A = {r["seed"]: r for r in map(json.loads, open(sys.argv[1]))}
B = {r["seed"]: r for r in map(json.loads, open(sys.argv[2]))}
sel = set(map(int, open(sys.argv[3]).read().split()))
val = list(map(int, open(sys.argv[4]).read().split()))
fam = sys.argv[6]
marked = {int(n[len(fam) + 1:]) for n in os.listdir(sys.argv[5]) if n.startswith(fam + "_")}
key = lambda r: (r["reached"], r["contacts"], r["contacts_moving"], r["time_to_goal_s"])
bad = [s for s in val if key(A[s]) != key(B[s])]
same_digest = sum(A[s]["digest"] == B[s]["digest"] for s in val)
print(f"{fam}: {len(sel)} selected, {len(marked & sel)} of them marked (branch decided), {len(marked - sel)} marked outside the selection; "
      f"validation {len(val)}: {len(val) - len(bad)} same outcome, {same_digest} same digest; differing: {bad}")
changed = sorted(s for s in sel if key(A[s]) != key(B[s]))
print(f"  selected seeds whose outcome changed: {len(changed)}: " + ", ".join(
    f"{s} ({A[s]['reached']},{A[s]['contacts']},{A[s]['time_to_goal_s']} -> {B[s]['reached']},{B[s]['contacts']},{B[s]['time_to_goal_s']}){'' if s in marked else ' UNMARKED'}" for s in changed))
with open(sys.argv[7], "w") as fh:
    for s in sorted(A):
        fh.write(json.dumps(B[s] if s in sel else A[s]) + "\n")
