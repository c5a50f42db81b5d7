/* STREAM-like triad a = b + s c on three float32 arrays (OpenMP); prints GB/s (3 arrays counted). */
#include <stdio.h>
#include <stdlib.h>
#include <omp.h>
int main(int argc, char **argv) {
    long n = argc > 1 ? atol(argv[1]) : 50000000L;
    int reps = argc > 2 ? atoi(argv[2]) : 10;
    float *a = malloc(n * sizeof(float)), *b = malloc(n * sizeof(float)), *c = malloc(n * sizeof(float));
    #pragma omp parallel for
    for (long i = 0; i < n; i++) { a[i] = 0.f; b[i] = 1.f; c[i] = 2.f; }
    double best = 1e30;
    for (int r = 0; r < reps; r++) {
        double t0 = omp_get_wtime();
        #pragma omp parallel for
        for (long i = 0; i < n; i++) a[i] = b[i] + 3.f * c[i];
        double t = omp_get_wtime() - t0;
        if (t < best) best = t;
    }
    printf("%.3f %f\n", 3.0 * 4.0 * n / best / 1e9, a[n / 2]);
    return 0;
}
