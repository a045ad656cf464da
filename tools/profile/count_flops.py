#!/usr/bin/env python3
"""Floating-point operation count of an icount trace (icount.c output), by disassembly.

  count_flops.py ICOUNT_OUT BINARY [--envs=N] [--mnemonics]

Every counted runtime ip is mapped (the '#map' lines) to its DSO and file address, and to its
instruction in `objdump -d` of that DSO (the traced BINARY, libm, libc, ...). flops = executions x
lanes x ops: lanes from the destination register (zmm/ymm/xmm = 512/256/128 bits over 32-bit ps or
64-bit pd elements; ss/sd and x87 = 1), ops = 2 for the FMA family, 1 for add/sub/mul/div/sqrt
(div/sqrt also shown apart). Masked ({%kN}) instructions are counted at full width; their share is
printed, and the part whose mask register was last set by a NaN test (vcmpneq x, x: lanes live
only for NaN inputs; a linear scan in address order, so a heuristic). min/max, compare, blend,
convert, FP logic and round/scale/approximation instructions are "non-flop FP instructions":
counted as instructions only (min/max also as lane-ops).
Categories of the traced binary follow classify_env.py: dynamics kernel, sensor noise (rng.hpp
inlined into observe_lanes), rest of the env; other DSOs are reported each on its own.
"""
import collections, os, re, subprocess, sys

args = [a for a in sys.argv[1:] if not a.startswith('--')]
envs = int(next((a.split('=')[1] for a in sys.argv if a.startswith('--envs=')), 4096))
show_mn = '--mnemonics' in sys.argv
path, binary = args[0], args[1]
bname = os.path.basename(binary)

maps, counts, calls, total_hdr = [], [], 1, None
for line in open(path):
    if line.startswith('# calls'):
        p = line.split(); calls = int(p[2]); total_hdr = int(p[4])
    elif line.startswith('#map '):
        p = line[5:].split()
        lo, hi = (int(x, 16) for x in p[0].split('-'))
        if len(p) > 5: maps.append((lo, hi, int(p[2], 16), p[5]))
    elif line.strip() and not line.startswith('#'):
        a, n = line.split(); counts.append((int(a, 16), int(n)))

def loads(f):  # PT_LOAD (offset, vaddr, filesz): file offset -> link-time address
    out = subprocess.run(['readelf', '-lW', f], capture_output=True, text=True).stdout
    return [(int(p[1], 16), int(p[2], 16), int(p[4], 16)) for p in (l.split() for l in out.splitlines())
            if p and p[0] == 'LOAD']
seg = {}
def file_addr(ip):
    for lo, hi, off, f in maps:
        if lo <= ip < hi:
            fo = ip - lo + off
            if f not in seg: seg[f] = loads(f)
            for o, v, sz in seg[f]:
                if o <= fo < o + sz: return f, fo - o + v
    return '?', ip

per_dso = collections.defaultdict(list)  # dso path -> [(addr, n)]
for ip, n in counts:
    f, a = file_addr(ip); per_dso[f].append((a, n))

LINE = re.compile(r'^\s*([0-9a-f]+):\s+(.*)$'); SYM = re.compile(r'^[0-9a-f]+ <(.+)>:$')
def disasm(f, addrs):
    """addr -> (mnemonic, operands, symbol) for the range spanning addrs."""
    out = subprocess.run(['objdump', '-d', '-w', '--no-show-raw-insn', '--start-address=%#x' % min(addrs),
                          '--stop-address=%#x' % (max(addrs) + 16), f], capture_output=True, text=True).stdout
    res, sym = {}, '?'
    for l in out.splitlines():
        m = SYM.match(l)
        if m: sym = m.group(1); continue
        m = LINE.match(l)
        if m:
            t = m.group(2).split(None, 1)
            while t and t[0] in ('rep', 'repz', 'repnz', 'lock', 'notrack', 'bnd', 'data16', '{vex}', '{evex}'):
                t = t[1].split(None, 1) if len(t) > 1 else []
            if t: res[int(m.group(1), 16)] = (t[0], t[1].split('#')[0].strip() if len(t) > 1 else '', sym)
    return res

def chains(addrs):  # addr -> [(function, file, line)], innermost first (addr2line -i)
    out = subprocess.run(['addr2line', '-a', '-i', '-f', '-C', '-e', binary], input='\n'.join(map(hex, addrs)),
                         capture_output=True, text=True).stdout.splitlines()
    res, cur, i = {}, None, 0
    while i < len(out):
        if out[i].startswith('0x'): cur = int(out[i], 16); res[cur] = []; i += 1; continue
        fl, _, ln = out[i + 1].rpartition(':'); ln = ln.split()[0] if ln else '0'
        res[cur].append((out[i], fl.split('/')[-1], int(ln) if ln.isdigit() else 0)); i += 2
    return res

def category(sym, ch):  # the rules of classify_env.py, coarsened
    if 'step_block' in sym and 'range' not in sym: return 'dynamics kernel (step_block, dynamics.cpp)'
    if 'step_blocks_range' in sym:
        ln = next((l for f, fl, l in reversed(ch) if fl == 'docking_env.cpp'), None)
        if ln is not None and 392 <= ln <= 394: return 'dynamics kernel (step_block, dynamics.cpp)'
    if 'observe_lanes' in sym and any(fl == 'rng.hpp' for _, fl, _ in ch):
        return 'sensor noise (Box-Muller, hash)'
    return 'rest of the env'

FMA = re.compile(r'^v?f(n?m(add|sub)|maddsub|msubadd)(132|213|231)?(p[sdh]|s[sdh])[xy]?$')
BASIC = re.compile(r'^v?(add|sub|mul|addsub|hadd|hsub)(p[sd]|s[sd])[xy]?$')
DIVSQ = re.compile(r'^v?(div|sqrt)(p[sd]|s[sd])[xy]?$')
MINMAX = re.compile(r'^v?(min|max)(p[sd]|s[sd])[xy]?$')
X87 = re.compile(r'^fi?(add|sub|subr|mul|div|divr)[pslt]?$|^fsqrt$')
NONFLOP = [('compare', re.compile(r'^v?(cmp\w*(p[sd]|s[sd])|u?comis[sd]|fpclass\w+)$|^fu?comi?p?$')),
           ('blend', re.compile(r'^v?blend(v|m)?p[sd]$')),
           ('convert', re.compile(r'^v?cvt\w+$')),
           ('FP logic', re.compile(r'^v?(and|andn|or|xor)p[sd]$')),
           ('round/scale/approx', re.compile(r'^v?(round|rndscale|reduce|getexp|getmant|scalef|range|fixupimm|'
                                             r'rcp|rsqrt|rcp14|rsqrt14|rcp28|rsqrt28)(p[sd]|s[sd])$'))]
REG = re.compile(r'%([xyz])mm\d+')

def lanes(mn, ops):
    if X87.match(mn): return 1, 'd'
    suf = re.sub(r'[xy]$', '', mn)[-2:]
    el = 'f' if suf in ('ps', 'ss') else 'd'
    if suf[0] == 's': return 1, el
    regs = REG.findall(ops)
    w = {'x': 128, 'y': 256, 'z': 512}[regs[-1]] if regs else 128  # AT&T: destination last
    return w // (32 if el == 'f' else 64), el

def operands(ops):  # split at commas outside () and {}
    out, depth, cur = [], 0, ''
    for ch_ in ops:
        depth += ch_ in '({'; depth -= ch_ in ')}'
        if ch_ == ',' and depth == 0: out.append(cur.strip()); cur = ''
        else: cur += ch_
    return out + [cur.strip()] if cur.strip() else out

ORDER = ['dynamics kernel (step_block, dynamics.cpp)', 'sensor noise (Box-Muller, hash)', 'rest of the env']
tot = collections.Counter(); mnem = collections.Counter()
cat_rows = collections.OrderedDict((c, collections.Counter()) for c in ORDER)
def row(c): return cat_rows.setdefault(c, collections.Counter())
missing = 0
for f, lst in sorted(per_dso.items(), key=lambda x: -sum(n for _, n in x[1])):
    dis = disasm(f, [a for a, _ in lst]); cnt = dict(lst)
    missing += sum(n for a, n in lst if a not in dis)
    mine = os.path.basename(f) == bname
    ch = chains(list(cnt)) if mine else {}
    # Mask origin, by a linear scan in address order (a heuristic across branches): a k register
    # last written by a self-compare `vcmpneq/unord x, x` selects only NaN lanes.
    kmask = {}
    for a, (mn, ops, sym) in dis.items():
        opl = operands(ops)
        n = cnt.get(a, 0)
        if n:
            c = category(sym, ch.get(a, [])) if mine else os.path.basename(f)
            r = row(c); r['instr'] += n
            kind, k = None, 1
            if FMA.match(mn): kind, k = 'fma', 2
            elif BASIC.match(mn) or X87.match(mn): kind = 'addmul'
            elif DIVSQ.match(mn): kind = 'divsqrt'
            elif MINMAX.match(mn): kind = 'minmax'
            else:
                kind = next((nm for nm, rx in NONFLOP if rx.match(mn)), None)
                if kind: r['nonflop_instr'] += n; r['nf:' + kind] += n; mnem[(mn, kind)] += n
            if kind in ('fma', 'addmul', 'divsqrt', 'minmax'):
                l, el = lanes(mn, ops)
                mnem[(mn, '%s x%d' % (kind, l * k))] += n
                if kind == 'minmax':
                    r['nonflop_instr'] += n; r['nf:minmax'] += n; r['minmax_lanes'] += n * l
                else:
                    fl = n * l * k
                    r['fp_instr'] += n; r['flops'] += fl; r['flops_' + el] += fl; r[kind] += fl
                    m = re.search(r'\{%(k[1-7])\}', opl[-1]) if opl else None
                    if m:
                        r['masked_flops'] += fl
                        if kmask.get(m.group(1)) == 'nan': r['nan_flops'] += fl
        md = re.match(r'^%(k[0-7])', opl[-1]) if opl else None
        if md:  # track what each mask register holds
            src = opl[:-1]
            if re.match(r'^vcmp(neq|unord)\w*p[sd]$', mn) and len(src) == 2 and src[0] == src[1]:
                kmask[md.group(1)] = 'nan'
            elif mn.startswith('kmov') and src and re.match(r'^%k[0-7]$', src[0]):
                kmask[md.group(1)] = kmask.get(src[0][1:])
            else: kmask[md.group(1)] = None

for r in cat_rows.values(): tot.update(r)
steps = calls * envs
print('trace: %d calls x %d envs; %d instructions counted (header %s), %d not found in disassembly'
      % (calls, envs, tot['instr'], total_hdr, missing))
hdr = '%-44s %9s %9s %8s %8s %8s %7s %7s'
print(hdr % ('category (per env step)', 'instr', 'FP-arith', 'flops', 'f32', 'f64', 'div/sq', 'masked'))
for c, r in list(cat_rows.items()) + [('TOTAL', tot)]:
    print('%-44s %9.1f %9.1f %8.1f %8.1f %8.1f %7.1f %7.1f' % (
        c[:44], r['instr'] / steps, r['fp_instr'] / steps, r['flops'] / steps, r['flops_f'] / steps,
        r['flops_d'] / steps, r['divsqrt'] / steps, r['masked_flops'] / steps))
print('flops per step() call: %.0f; per env step: %.1f (FMA %.1f, add/sub/mul %.1f, div/sqrt %.1f)' % (
    tot['flops'] / calls, tot['flops'] / steps, tot['fma'] / steps, tot['addmul'] / steps, tot['divsqrt'] / steps))
print('FP-arithmetic instructions: %.1f %% of executed instructions; non-flop FP instructions %.1f %%, per env step %s'
      % (100 * tot['fp_instr'] / tot['instr'], 100 * tot['nonflop_instr'] / tot['instr'],
         {k[3:]: round(v / steps, 1) for k, v in tot.items() if k.startswith('nf:')}))
print('min/max lane-ops (not in flops): %.1f per env step; masked share of flops %.1f %%, of which %.1f flops per'
      ' env step under a NaN-only mask (x != x)' % (tot['minmax_lanes'] / steps,
      100 * tot['masked_flops'] / max(tot['flops'], 1), tot['nan_flops'] / steps))
if show_mn:
    for (mn, k), n in mnem.most_common(): print('%10.2f  %-16s %s' % (n / steps, mn, k))
