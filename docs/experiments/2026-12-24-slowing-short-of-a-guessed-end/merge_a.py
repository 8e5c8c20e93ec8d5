"""merge_a.py B.jsonl MARKDIR FAMILY A-marked.jsonl OUT.jsonl: arm A's rows = A's own runs on the
seeds where B's new branch fired (marked), B's rows elsewhere (there A and B run the same code
path: identical runs).  Also checks the validation seeds (unmarked, run by A too): equal digests."""
import json, os, sys
bpath, markdir, fam, apath, out = sys.argv[1:6]
B = [json.loads(l) for l in open(bpath) if json.loads(l)['family'] == fam]
A = {json.loads(l)['seed']: json.loads(l) for l in open(apath)}
marked = {int(n[len(fam) + 1:]) for n in os.listdir(markdir) if n.startswith(fam + '_') and n[len(fam) + 1:].isdigit()}
same = diff = 0
with open(out, 'w') as fh:
    for b in B:
        s = b['seed']
        if s in marked:
            row = A[s]
        else:
            row = b
            if s in A:
                if A[s]['digest'] == b['digest']: same += 1
                else: diff += 1; print('VALIDATION MISMATCH', fam, s)
        fh.write(json.dumps(row) + '\n')
print(f"{fam}: {len(B)} rows, {len(marked)} marked (run by A), validation equal {same}, differ {diff}")
