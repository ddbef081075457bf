/* Evaluate a vdsl field and its gradient from C: the pyroclastic sphere of ../pyro.vol.
 *
 * Build with `make`; run `./embed X Y Z`. Prints the value, the gradient, and a central
 * difference of the value for comparison.
 */
#include <stdio.h>
#include <stdlib.h>
#include "field.h"

int main(int argc, char **argv) {
  vdsl_real p[3] = {0.5f, 0.25f, 0.75f};
  for (int i = 1; i < argc && i <= 3; ++i) p[i - 1] = (vdsl_real)atof(argv[i]);
  vdsl_real v, g[3];
  vdsl_pyro(p[0], p[1], p[2], &v);
  vdsl_pyro_grad(p[0], p[1], p[2], g);
  printf("value %.9g\n", (double)v);
  printf("grad %.9g %.9g %.9g\n", (double)g[0], (double)g[1], (double)g[2]);

  /* the batch entry: several points at once, xyz interleaved */
  vdsl_real pts[6] = {p[0], p[1], p[2], 0, 0, 0}, vals[2];
  vdsl_pyro_batch(2, pts, vals);
  printf("batch %.9g %.9g\n", (double)vals[0], (double)vals[1]);

  const vdsl_real h = 1e-3f;
  vdsl_real fd[3];
  for (int k = 0; k < 3; ++k) {
    vdsl_real a[3] = {p[0], p[1], p[2]}, b[3] = {p[0], p[1], p[2]}, fa, fb;
    a[k] += h; b[k] -= h;
    vdsl_pyro(a[0], a[1], a[2], &fa);
    vdsl_pyro(b[0], b[1], b[2], &fb);
    fd[k] = (fa - fb) / (2 * h);
  }
  printf("fd %.9g %.9g %.9g\n", (double)fd[0], (double)fd[1], (double)fd[2]);
  return 0;
}
