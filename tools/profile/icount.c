// icount: exact dynamic instruction counts of one function of a (PIE) program, by ptrace
// single-stepping. Valgrind 3.19 cannot decode AVX-512 and the VM has no PMU, so this is how the
// native -march=native build is counted.
//   icount OUT FUNC_FILE_OFFSET SKIP CALLS -- prog args...
// Runs prog; the first SKIP calls of the function run at full speed (breakpoint stepped over),
// the next CALLS are single-stepped from entry to return. OUT gets "ip count" lines (runtime
// addresses) and a copy of /proc/PID/maps, to resolve later.
#define _GNU_SOURCE
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/user.h>
#include <sys/wait.h>
#include <unistd.h>

typedef struct { uint64_t ip, n; } Ent;
static Ent* tab; static size_t cap = 1 << 20;
static void add(uint64_t ip) {
  size_t h = (ip * 0x9e3779b97f4a7c15ull) >> 44;
  for (;; h = (h + 1) & (cap - 1)) {
    if (tab[h].ip == ip) { tab[h].n++; return; }
    if (tab[h].ip == 0) { tab[h].ip = ip; tab[h].n = 1; return; }
  }
}
static uint64_t find_base(pid_t pid, const char* exe) {
  char p[64]; snprintf(p, sizeof p, "/proc/%d/maps", pid);
  FILE* f = fopen(p, "r"); char line[512]; uint64_t base = 0;
  while (fgets(line, sizeof line, f)) {
    uint64_t lo, off; char path[400] = "";
    if (sscanf(line, "%lx-%*lx %*s %lx %*s %*s %399s", &lo, &off, path) >= 2 && strstr(path, exe) && off == 0) { base = lo; break; }
  }
  fclose(f); return base;
}
int main(int argc, char** argv) {
  if (argc < 7) { fprintf(stderr, "usage: icount OUT FUNC_OFF SKIP CALLS -- prog args\n"); return 2; }
  const char* out = argv[1]; uint64_t foff = strtoull(argv[2], 0, 0);
  long skip = atol(argv[3]), calls = atol(argv[4]); char** prog = argv + 6;
  tab = calloc(cap, sizeof(Ent));
  pid_t pid = fork();
  if (pid == 0) { ptrace(PTRACE_TRACEME, 0, 0, 0); execv(prog[0], prog); perror("execv"); _exit(127); }
  int st; waitpid(pid, &st, 0);  // stopped at exec
  const char* exe = strrchr(prog[0], '/') ? strrchr(prog[0], '/') + 1 : prog[0];
  uint64_t base = find_base(pid, exe), fa = base + foff;
  long orig = ptrace(PTRACE_PEEKTEXT, pid, fa, 0);
  long bp = (orig & ~0xffL) | 0xcc;
  ptrace(PTRACE_POKETEXT, pid, fa, bp);
  long hit = 0; uint64_t total = 0; uint64_t per_call_min = UINT64_MAX, per_call_max = 0;
  for (;;) {
    ptrace(PTRACE_CONT, pid, 0, 0); waitpid(pid, &st, 0);
    if (WIFEXITED(st) || WIFSIGNALED(st)) break;
    if (WSTOPSIG(st) != SIGTRAP) { ptrace(PTRACE_CONT, pid, 0, WSTOPSIG(st)); continue; }
    struct user_regs_struct r; ptrace(PTRACE_GETREGS, pid, 0, &r);
    if (r.rip - 1 != fa) continue;
    r.rip = fa; ptrace(PTRACE_SETREGS, pid, 0, &r);
    ptrace(PTRACE_POKETEXT, pid, fa, orig);
    ++hit;
    if (hit <= skip) {
      ptrace(PTRACE_SINGLESTEP, pid, 0, 0); waitpid(pid, &st, 0);
      ptrace(PTRACE_POKETEXT, pid, fa, bp); continue;
    }
    uint64_t ret = (uint64_t)ptrace(PTRACE_PEEKDATA, pid, r.rsp, 0), rsp0 = r.rsp, n = 0;
    for (;;) {
      add(r.rip); ++n;
      ptrace(PTRACE_SINGLESTEP, pid, 0, 0); waitpid(pid, &st, 0);
      if (WIFEXITED(st)) break;
      ptrace(PTRACE_GETREGS, pid, 0, &r);
      if (r.rip == ret && r.rsp > rsp0) break;
    }
    total += n; if (n < per_call_min) per_call_min = n; if (n > per_call_max) per_call_max = n;
    fprintf(stderr, "call %ld: %lu instructions\n", hit, (unsigned long)n);
    if (hit - skip >= calls) break;
    ptrace(PTRACE_POKETEXT, pid, fa, bp);
  }
  FILE* f = fopen(out, "w");
  fprintf(f, "# calls %ld total %lu min %lu max %lu base %lx\n", calls, (unsigned long)total, (unsigned long)per_call_min, (unsigned long)per_call_max, (unsigned long)base);
  char p[64]; snprintf(p, sizeof p, "/proc/%d/maps", pid);
  FILE* m = fopen(p, "r"); char line[512];
  while (m && fgets(line, sizeof line, m)) fprintf(f, "#map %s", line);
  if (m) fclose(m);
  for (size_t i = 0; i < cap; ++i) if (tab[i].ip) fprintf(f, "%lx %lu\n", (unsigned long)tab[i].ip, (unsigned long)tab[i].n);
  fclose(f);
  kill(pid, SIGKILL); waitpid(pid, &st, 0);
  return 0;
}
