#!/usr/bin/env python3
"""icount output -> the JSONL of ipchains.py (n = instructions executed at that address)."""
import bisect, json, subprocess, sys
path, binary = sys.argv[1], sys.argv[2]
maps, counts = [], []
for line in open(path):
    if line.startswith('#map '):
        p = line[5:].split()
        lo, hi = (int(x, 16) for x in p[0].split('-'))
        maps.append((lo, hi, int(p[2], 16), p[5] if len(p) > 5 else p[-1]))
    elif not line.startswith('#'):
        a, n = line.split(); counts.append((int(a, 16), int(n)))
def where(ip):
    for lo, hi, off, f in maps:
        if lo <= ip < hi: return f, ip - lo + off
    return '?', ip
symtabs = {}
def debugfile(f):
    import re
    m = re.search(r'Build ID: ([0-9a-f]+)', subprocess.run(['readelf', '-n', f], capture_output=True, text=True).stdout)
    import os
    if m:
        d = '/usr/lib/debug/.build-id/%s/%s.debug' % (m.group(1)[:2], m.group(1)[2:])
        if os.path.exists(d): return d
    return None
def syms(f):
    if f not in symtabs:
        d = debugfile(f) if not f.endswith(binary.split('/')[-1]) else None
        out = subprocess.run(['nm', '-D', '--defined-only', f], capture_output=True, text=True).stdout
        out += subprocess.run(['nm', '--defined-only', d or f], capture_output=True, text=True).stdout
        s = sorted({(int(p[0], 16), p[2]) for p in (l.split() for l in out.splitlines()) if len(p) == 3 and p[1] in 'tTwWiI'})
        symtabs[f] = ([a for a, _ in s], [n for _, n in s])
    return symtabs[f]
def symof(f, off):
    a, n = syms(f); i = bisect.bisect_right(a, off) - 1
    return n[i] if i >= 0 else '?'
rows = []
mine = []
for ip, n in counts:
    f, off = where(ip)
    if f.endswith('/' + binary.split('/')[-1]): mine.append((off, n))
    else: rows.append({'n': n, 'dso': f.split('/')[-1], 'sym': symof(f, off) if f != '?' else '?', 'addr': None, 'chain': []})
out = subprocess.run(['addr2line', '-a', '-i', '-f', '-C', '-e', binary], input='\n'.join(hex(a) for a, _ in mine),
                     capture_output=True, text=True).stdout.splitlines()
chains, cur, i = {}, None, 0
while i < len(out):
    if out[i].startswith('0x'): cur = int(out[i], 16); chains[cur] = []; i += 1; continue
    fl, _, ln = out[i + 1].rpartition(':'); ln = ln.split()[0] if ln else '0'
    chains[cur].append([out[i], fl.split('/')[-1], int(ln) if ln.isdigit() else 0]); i += 2
for off, n in mine:
    rows.append({'n': n, 'dso': binary.split('/')[-1], 'sym': symof(binary, off), 'addr': off, 'chain': chains.get(off, [])})
for r in rows: print(json.dumps(r))
