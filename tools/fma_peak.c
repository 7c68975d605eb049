/* FMA peak of this CPU in f32 GFLOP/s, on 1 and 2 threads (AVX-512 if available, else
 * AVX2+FMA). Each thread runs independent FMA chains long enough to hide the latency.
 *
 *   gcc -O3 -march=native -pthread tools/fma_peak.c -o /tmp/fma_peak && /tmp/fma_peak
 */
#include <immintrin.h>
#include <pthread.h>
#include <stdio.h>
#include <time.h>

#define ITERS 200000000L
#define CHAINS 12

#if defined(__AVX512F__)
typedef __m512 vec;
#define LANES 16
#define SET1 _mm512_set1_ps
#define FMA _mm512_fmadd_ps
#define ADD _mm512_add_ps
#define STORE _mm512_storeu_ps
#define ISA "AVX-512"
#else
typedef __m256 vec;
#define LANES 8
#define SET1 _mm256_set1_ps
#define FMA _mm256_fmadd_ps
#define ADD _mm256_add_ps
#define STORE _mm256_storeu_ps
#define ISA "AVX2+FMA"
#endif

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

static double cpu_now(void) {
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

/* CPU seconds each worker spent: on a shared machine, flops per CPU second is the
 * kernel's speed, flops per wall second what the machine gives right now. */
static double cpu_secs[2];
static float sink[2][LANES];

static void *work(void *out) {
    double cpu_start = cpu_now();
    vec acc[CHAINS];
    vec a = SET1(0.999999f), b = SET1(1e-7f);
    for (int i = 0; i < CHAINS; i++) acc[i] = SET1((float)i);
    for (long it = 0; it < ITERS / 100; it++) {
        for (int r = 0; r < 100; r++) {
            for (int i = 0; i < CHAINS; i++) acc[i] = FMA(acc[i], a, b);
        }
    }
    vec s = acc[0];
    for (int i = 1; i < CHAINS; i++) s = ADD(s, acc[i]);
    STORE((float *)out, s);
    cpu_secs[(float(*)[LANES])out - sink] = cpu_now() - cpu_start;
    return NULL;
}

int main(void) {
    for (int threads = 1; threads <= 2; threads++) {
        pthread_t t[2];
        double start = now();
        for (int i = 0; i < threads; i++) pthread_create(&t[i], NULL, work, sink[i]);
        for (int i = 0; i < threads; i++) pthread_join(t[i], NULL);
        double secs = now() - start;
        double flops = 2.0 * LANES * CHAINS * (double)(ITERS / 100 * 100) * threads;
        double cpu = 0;
        for (int i = 0; i < threads; i++) cpu += cpu_secs[i];
        printf("{\"isa\": \"%s\", \"threads\": %d, \"gflops\": %.1f, \"gflops_per_cpu_second\": %.1f}\n",
               ISA, threads, flops / secs / 1e9, flops / cpu / 1e9);
    }
    return sink[0][0] == 12345.0f; /* keep the results alive */
}
