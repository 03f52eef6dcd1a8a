/*
 * What the timing harnesses share: their command line (POINTS_FILE ROUNDS STEPS) and their points
 * file (n operating points of a harness's number of doubles each, n a power of two: the harnesses
 * cycle through them with a mask). Included once by each harness.
 */
#ifndef BENCH_POINTS_H
#define BENCH_POINTS_H

#include <stdio.h>
#include <stdlib.h>

/* The points of argv[1] (malloc'd; *n of them), ROUNDS in 1..max_rounds and STEPS > 0; on any
 * problem one line on stderr and NULL. */
static double *harness_points(int argc, char **argv, long n_values, int max_rounds, int *rounds, long *steps,
                              long *n)
{
  FILE *file;
  double *points;

  if (argc != 4) {
    fprintf(stderr, "usage: %s POINTS_FILE ROUNDS STEPS\n", argv[0]);
    return NULL;
  }
  *rounds = atoi(argv[2]);
  *steps = atol(argv[3]);
  if (*rounds < 1 || *rounds > max_rounds || *steps < 1) {
    fprintf(stderr, "ROUNDS must be in 1..%d and STEPS positive\n", max_rounds);
    return NULL;
  }
  file = fopen(argv[1], "rb");
  if (!file || fseek(file, 0, SEEK_END) != 0) {
    fprintf(stderr, "cannot read %s\n", argv[1]);
    if (file)
      fclose(file);
    return NULL;
  }
  *n = ftell(file) / (long)((size_t)n_values * sizeof(double));
  rewind(file);
  if (*n < 1 || (*n & (*n - 1)) != 0) {
    fprintf(stderr, "%s: the number of points must be a power of two\n", argv[1]);
    fclose(file);
    return NULL;
  }
  points = malloc((size_t)(*n * n_values) * sizeof *points);
  if (!points || fread(points, sizeof *points, (size_t)(*n * n_values), file) != (size_t)(*n * n_values)) {
    fprintf(stderr, "cannot read %s\n", argv[1]);
    free(points);
    fclose(file);
    return NULL;
  }
  fclose(file);
  return points;
}

#endif
