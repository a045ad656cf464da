#!/usr/bin/env python3
"""perf script (-F ip,sym,symoff,dso --no-demangle) on stdin -> per-address sample counts with the
DWARF inline chain of each address of BINARY (addr2line -i). Writes JSON lines:
{"n": samples, "dso": ..., "sym": ..., "addr": file address or null, "chain": [[func, file, line], ...] innermost first}"""
import collections, json, re, subprocess, sys
binary = sys.argv[1]
base = binary.split('/')[-1]
nm = {}
for line in subprocess.run(['nm', binary], capture_output=True, text=True).stdout.splitlines():
    p = line.split()
    if len(p) == 3: nm[p[2]] = int(p[0], 16)
cnt = collections.Counter()
rx = re.compile(r'^\s*([0-9a-f]+)\s+(\S+?)(?:\+0x([0-9a-f]+))?\s+\((.*)\)\s*$')
for line in sys.stdin:
    m = rx.match(line)
    if not m: continue
    ip, sym, off, dso = m.groups()
    if dso.endswith('/' + base) and sym in nm and off is not None:
        cnt[(dso, sym, nm[sym] + int(off, 16))] += 1
    else:
        cnt[(dso, sym, None)] += 1
addrs = sorted({a for (_, _, a) in cnt if a is not None})
chains = {}
if addrs:
    out = subprocess.run(['addr2line', '-a', '-i', '-f', '-C', '-e', binary], input='\n'.join(hex(a) for a in addrs),
                         capture_output=True, text=True).stdout.splitlines()
    cur = None; i = 0
    while i < len(out):
        if out[i].startswith('0x'):
            cur = int(out[i], 16); chains[cur] = []; i += 1; continue
        func = out[i]; loc = out[i + 1] if i + 1 < len(out) else '??:0'; i += 2
        f, _, l = loc.rpartition(':')
        l = l.split()[0] if l else '0'
        chains[cur].append([func, f.split('/')[-1], int(l) if l.isdigit() else 0])
for (dso, sym, a), n in cnt.items():
    print(json.dumps({'n': n, 'dso': dso.split('/')[-1], 'sym': sym, 'addr': a, 'chain': chains.get(a, [])}))
