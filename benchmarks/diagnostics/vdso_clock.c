/* Diagnostic only: a clock() that reads CLOCK_MONOTONIC, which the vDSO serves without a
 * system call.  CasADi times every callback of its SUNDIALS integrators with two clock()
 * calls (FStats::tic/toc in OracleFunction::calc_function, whatever record_time says); on a
 * machine where that system call is expensive, preloading this library shows what a run
 * costs without them.  It makes CasADi's t_proc_* statistics wall times; never use it for
 * results.
 *
 *   gcc -O2 -shared -fPIC -o /tmp/vdso_clock.so benchmarks/diagnostics/vdso_clock.c
 *   LD_PRELOAD=/tmp/vdso_clock.so python benchmarks/bench_simulate.py --out /tmp/shim.txt
 */
#include <time.h>

clock_t clock(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (clock_t)(t.tv_sec * (CLOCKS_PER_SEC) + t.tv_nsec / (1000000000L / CLOCKS_PER_SEC));
}
