#!/usr/bin/env python3
"""Flat (no call graph) perf samples of otter_train -> groups. stdin: perf script -F tid,sym,dso --no-inline"""
import collections, re, sys
g, tids, tot = collections.Counter(), collections.Counter(), 0
for line in sys.stdin:
    p = line.strip()
    if not p: continue
    m = re.match(r'(\d+)\s+[0-9a-f]+\s+(.*)\s+\((.*)\)$', p)
    if not m: continue
    tid, sym, dso = m.group(1), m.group(2).strip(), m.group(3).split('/')[-1]
    tot += 1; tids[tid] += 1
    if dso.startswith('libopenblas'):
        k = 'OpenBLAS sgemm_kernel_HASWELL' if 'sgemm_kernel' in sym else ('OpenBLAS packing (sgemm_*copy_HASWELL)' if 'copy' in sym else 'OpenBLAS other (' + sym + ')')
    elif dso == 'otter_train':
        if 'FastTanh' in sym or 'fast_tanh' in sym: k = 'fast tanh fwd/bwd (Eigen, policy.cpp)'
        elif 'WorkerPool' in sym: k = 'worker pool spin (WorkerPool::loop/run)'
        elif 'compute_gae' in sym: k = 'GAE loop'
        elif re.search(r'otter::(DockingEnv|\(anonymous namespace\)::(observe|step_block)|step_blocks|BatchState)', sym): k = 'env step (otter_core)'
        else: k = 'otter_rl other (' + sym[:40] + ')'
    elif dso.startswith('libc.so'):
        if re.search(r'mem(move|cpy|set)', sym): k = 'libc memmove/memset'
        elif re.search(r'malloc|free|chunk|consolidate|calloc|memalign|tcache', sym): k = 'malloc/free'
        elif 'sched_yield' in sym: k = 'worker pool spin (sched_yield)'
        else: k = 'libc other'
    elif dso.startswith('libtorch_cpu'):
        k = 'libtorch_cpu, unnamed (ATen kernels + static dispatch wrappers)' if sym.startswith('[') or sym.startswith('0x') else 'libtorch_cpu, named (TensorIterator, autograd engine, dispatch)'
    elif dso.startswith('libc10') or dso.startswith('libstdc++') or dso.startswith('libtorch.so'): k = 'libc10/libstdc++ (TensorImpl, refcounts, operator new)'
    elif 'kernel' in dso: k = 'kernel'
    elif dso.startswith('ld-linux'): k = 'ld.so (startup, __tls_get_addr)'
    elif dso.startswith('libsleef'): k = 'sleef (ATen exp)'
    else: k = 'other (' + dso + ')'
    g[k] += 1
print('samples', tot, 'threads', dict(tids))
for k, v in g.most_common(): print('%6.2f%%  %6d  %s' % (100 * v / tot, v, k))
