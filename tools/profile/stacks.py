#!/usr/bin/env python3
"""perf script -F comm,tid,ip,sym,dso (with call graphs) -> list of samples [(tid, [(sym, dso), ...] leaf first)]"""
import pickle, sys
samples, cur = [], None
for line in open(sys.argv[1]):
    if not line.strip():
        if cur: samples.append(cur); cur = None
        continue
    if not line.startswith('\t') and not line.startswith(' '):
        p = line.split(); cur = (p[1] if len(p) > 1 else '?', []); continue
    s = line.strip().split(None, 1)
    if len(s) < 2: continue
    rest = s[1]; i = rest.rfind(' (')
    sym, dso = (rest[:i], rest[i + 2:-1]) if i >= 0 else (rest, '?')
    cur[1].append((sym, dso.split('/')[-1]))
if cur: samples.append(cur)
pickle.dump(samples, open(sys.argv[2], 'wb'))
print(len(samples), 'samples')
