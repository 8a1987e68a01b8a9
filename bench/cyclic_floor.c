/* The machine's own real-time floor for figure 6d of BENCHMARKS.md (bench/bench_graph.py compiles and runs it).
 *
 *     cyclic_floor PRIORITY SECONDS
 *
 * A cyclictest-like loop with no ROS, no Python and no work: SCHED_FIFO at PRIORITY (0 = normal scheduling),
 * memory locked, it sleeps to absolute deadlines t0 + k * 1 ms (clock_nanosleep, TIMER_ABSTIME, CLOCK_MONOTONIC)
 * for SECONDS and measures how late it woke up. On time = lateness <= one period, the definition the nodes use.
 * Whatever this loop misses, no node on the same machine can catch: it is the ceiling of figure 6d.
 * Prints one JSON object. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <sched.h>
#include <sys/mman.h>

#define PERIOD_NS 1000000LL

static long long now_ns(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (long long)t.tv_sec * 1000000000LL + t.tv_nsec;
}

static int compare(const void *a, const void *b) {
  long long x = *(const long long *)a, y = *(const long long *)b;
  return (x > y) - (x < y);
}

int main(int argc, char **argv) {
  if (argc != 3) {
    fprintf(stderr, "usage: cyclic_floor PRIORITY SECONDS\n");
    return 2;
  }
  int priority = atoi(argv[1]);
  long ticks = (long)(atof(argv[2]) * 1000.0);
  if (ticks <= 0) {
    fprintf(stderr, "cyclic_floor: SECONDS must be > 0\n");
    return 2;
  }
  const char *policy = "other";
  if (priority > 0) {
    struct sched_param param = {.sched_priority = priority};
    if (sched_setscheduler(0, SCHED_FIFO, &param) == 0) policy = "fifo";
  }
  int locked = mlockall(MCL_CURRENT | MCL_FUTURE) == 0;
  long long *lateness = calloc((size_t)ticks, sizeof(long long));
  if (lateness == NULL) return 1;
  long long epoch = (now_ns() / PERIOD_NS + 100) * PERIOD_NS;  /* 100 ms ahead */
  long late = 0, episodes = 0;
  int previous_late = 0;
  for (long k = 0; k < ticks; k++) {
    long long deadline = epoch + k * PERIOD_NS;
    struct timespec until = {(time_t)(deadline / 1000000000LL), (long)(deadline % 1000000000LL)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &until, NULL) != 0) {
    }
    lateness[k] = now_ns() - deadline;
    int is_late = lateness[k] > PERIOD_NS;
    late += is_late;
    episodes += is_late && !previous_late;
    previous_late = is_late;
  }
  qsort(lateness, (size_t)ticks, sizeof(long long), compare);
  printf("{\"ticks\": %ld, \"on_time_fraction\": %.6f, \"late_ticks\": %ld, \"late_episodes\": %ld, "
         "\"lateness_ms.p50\": %.4f, \"lateness_ms.p99\": %.4f, \"lateness_ms.p999\": %.4f, \"lateness_ms.max\": %.4f, "
         "\"scheduling\": \"%s %d\", \"memory_locked\": %s}\n",
         ticks, 1.0 - (double)late / (double)ticks, late, episodes, lateness[ticks / 2] / 1e6,
         lateness[(long)(ticks * 0.99)] / 1e6, lateness[(long)(ticks * 0.999)] / 1e6, lateness[ticks - 1] / 1e6,
         policy, priority > 0 ? priority : 0, locked ? "true" : "false");
  free(lateness);
  return 0;
}
