// Bilinear queries of the terrain maps (float64, 4 planes of ny*nx nodes: h, mu_px, k, f_r;
// node (i, j) at x0 + i*dx, y0 + j*dy), op for op as hemob_mj/physics/terrain.py
// (_cell, _height, sample_point). Beyond the grid, the edge values.
#include <math.h>

#include "hemob.h"
#include "laws.h"

typedef struct { long base; double tx, ty; } hm_cell;

static hm_cell cell(double px, double py, double x0, double dx, int nx, double y0, double dy, int ny) {
  const double fx = hm_min(hm_max((px - x0) / dx, 0.0), nx - 1.000001);
  const double fy = hm_min(hm_max((py - y0) / dy, 0.0), ny - 1.000001);
  const long i = (long)fx, j = (long)fy;
  hm_cell c = {j * (long)nx + i, fx - (double)i, fy - (double)j};
  return c;
}

static void height(const double* h, hm_cell c, int nx, double dx, double dy, double* out) {
  const double v00 = h[c.base], v10 = h[c.base + 1];
  const double v01 = h[c.base + nx], v11 = h[c.base + nx + 1];
  const double a = v00 + (v10 - v00) * c.tx;
  const double b = v01 + (v11 - v01) * c.tx;
  out[0] = a + (b - a) * c.ty;
  out[1] = ((v10 - v00) * (1 - c.ty) + (v11 - v01) * c.ty) / dx;
  out[2] = (b - a) / dy;
}

void hm_sample_point(const double* maps, double px, double py, double x0, double dx, int nx,
                     double y0, double dy, int ny, double out[6]) {
  const hm_cell c = cell(px, py, x0, dx, nx, y0, dy, ny);
  const long plane = (long)nx * ny;
  height(maps, c, nx, dx, dy, out);
  for (int q = 1; q < 4; q++) {
    const double* m = maps + q * plane;
    const double v00 = m[c.base];
    const double a = v00 + (m[c.base + 1] - v00) * c.tx;
    const double v01 = m[c.base + nx];
    const double b = v01 + (m[c.base + nx + 1] - v01) * c.tx;
    out[2 + q] = a + (b - a) * c.ty;
  }
}

void hm_sample_height_point(const double* maps, double px, double py, double x0, double dx, int nx,
                            double y0, double dy, int ny, double out[3]) {
  height(maps, cell(px, py, x0, dx, nx, y0, dy, ny), nx, dx, dy, out);
}
