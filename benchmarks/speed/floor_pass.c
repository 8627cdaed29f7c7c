/* The floor of the solver's contact iteration on this machine: the bare particle-particle
 * contact pass of sandsim.world.sim.kernels._solve_contacts (no shapes, no tool), on the neighbour
 * lists of a real pile, in plain C. Built and run by `benchmarks/speed/bench_sim.py --floor`:
 *
 *     cc -O3 -march=native -fopenmp floor_pass.c -o floor_pass -lm
 *     ./floor_pass DIR N M     (DIR holds p.bin: N x 3 float32, nb.bin: N x M int32,
 *                               nnb.bin: N int32, w.bin: N x M float32)
 *
 * Prints the median milliseconds of 4 Jacobi passes (each: snapshot copy, then every particle
 * applies its contacts one after the other), as in one substep's contact iterations. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <omp.h>

static void *load(const char *dir, const char *name, size_t bytes) {
    char path[4096];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "rb");
    if (!f) { perror(path); exit(2); }
    void *buf = malloc(bytes);
    if (fread(buf, 1, bytes, f) != bytes) { fprintf(stderr, "%s: short file\n", path); exit(2); }
    fclose(f);
    return buf;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc != 4) { fprintf(stderr, "usage: %s DIR N M\n", argv[0]); return 2; }
    int n = atoi(argv[2]), M = atoi(argv[3]);
    float *p0 = load(argv[1], "p.bin", (size_t)n * 12);
    int *nb = load(argv[1], "nb.bin", (size_t)n * M * 4);
    int *nnb = load(argv[1], "nnb.bin", (size_t)n * 4);
    float *w = load(argv[1], "w.bin", (size_t)n * M * 4);
    float *p = malloc((size_t)n * 12), *q = malloc((size_t)n * 12), *lam = calloc((size_t)n * M, 4);
    const float d = 0.005f;
    enum { REPS = 60 };
    double t[REPS];
    for (int rep = 0; rep < REPS; rep++) {
        memcpy(p, p0, (size_t)n * 12);
        double a = omp_get_wtime();
        for (int it = 0; it < 4; it++) {
#pragma omp parallel for schedule(static)
            for (int i = 0; i < n; i++) { q[3 * i] = p[3 * i]; q[3 * i + 1] = p[3 * i + 1]; q[3 * i + 2] = p[3 * i + 2]; }
#pragma omp parallel for schedule(static)
            for (int i = 0; i < n; i++) {
                float px = p[3 * i], py = p[3 * i + 1], pz = p[3 * i + 2];
                for (int s = 0; s < nnb[i]; s++) {
                    int j = nb[(size_t)i * M + s];
                    float dx = px - q[3 * j], dy = py - q[3 * j + 1], dz = pz - q[3 * j + 2];
                    float d2 = dx * dx + dy * dy + dz * dz;
                    if (d2 < d * d) {
                        float dist = sqrtf(d2), nx = 0.f, ny = 0.f, nz = 1.f;
                        if (dist > 1e-9f) { nx = dx / dist; ny = dy / dist; nz = dz / dist; }
                        float c = d - dist, k = w[(size_t)i * M + s] * c;
                        px += k * nx; py += k * ny; pz += k * nz;
                        lam[(size_t)i * M + s] += c;
                    }
                }
                p[3 * i] = px; p[3 * i + 1] = py; p[3 * i + 2] = pz;
            }
        }
        t[rep] = (omp_get_wtime() - a) * 1e3;
    }
    qsort(t, REPS, sizeof t[0], cmp);
    printf("%.4f\n", t[REPS / 2]);
    return 0;
}
