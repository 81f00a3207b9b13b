/* The soak's bare reference (scripts/soak): a 1 kHz loop on absolute
 * CLOCK_MONOTONIC deadlines under the daemons' real-time set-up (SCHED_FIFO
 * at the same priority, mlockall, 1 ns timer slack), doing no work. It runs
 * beside each demo run, so a stall of the host (the hypervisor, or a
 * non-preemptible kernel section: this VM's kernel is PREEMPT_NONE) shows
 * here too, while a stall of the daemons' own making does not.
 *
 *   soak-reference SECONDS PRIORITY STALL_MS
 *
 * Prints one line: ticks, lateness p99 and max (µs), the ticks later than
 * STALL_MS, and the wall-clock time (UTC) of the worst one. */
#define _GNU_SOURCE
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <time.h>

static long long ns(clockid_t c) {
  struct timespec t;
  clock_gettime(c, &t);
  return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
  long long x = *(const long long *)a, y = *(const long long *)b;
  return (x > y) - (x < y);
}

int main(int argc, char **argv) {
  if (argc != 4) {
    fprintf(stderr, "usage: soak-reference SECONDS PRIORITY STALL_MS\n");
    return 2;
  }
  long seconds = atol(argv[1]);
  struct sched_param sp = {.sched_priority = atoi(argv[2])};
  long long stall_ns = atoll(argv[3]) * 1000000LL;
  if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) { perror("sched_setscheduler"); return 1; }
  if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) { perror("mlockall"); return 1; }
  prctl(PR_SET_TIMERSLACK, 1UL, 0, 0, 0);
  long n = seconds * 1000;
  long long *late = calloc((size_t)n, sizeof *late);
  if (!late) { perror("calloc"); return 1; }
  memset(late, 0, (size_t)n * sizeof *late); /* fault the pages in */
  long long period = 1000000LL, deadline = ns(CLOCK_MONOTONIC) + period;
  long long worst = 0, worst_wall = 0;
  long stalls = 0;
  for (long i = 0; i < n; i++) {
    struct timespec d = {.tv_sec = deadline / 1000000000LL, .tv_nsec = deadline % 1000000000LL};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &d, NULL) != 0) {}
    long long now = ns(CLOCK_MONOTONIC), l = now - deadline;
    late[i] = l > 0 ? l : 0;
    if (late[i] > worst) { worst = late[i]; worst_wall = ns(CLOCK_REALTIME); }
    if (late[i] > stall_ns) stalls++;
    deadline = (l > period ? now : deadline) + period; /* resynchronise, as the daemons do */
  }
  qsort(late, (size_t)n, sizeof *late, cmp);
  time_t ws = (time_t)(worst_wall / 1000000000LL);
  struct tm tm;
  gmtime_r(&ws, &tm);
  printf("ticks %ld, lateness p99 %lld us, max %lld us at %02d:%02d:%02d UTC, %ld ticks later than %s ms\n",
         n, late[n * 99 / 100] / 1000, worst / 1000, tm.tm_hour, tm.tm_min, tm.tm_sec, stalls, argv[3]);
  return 0;
}
