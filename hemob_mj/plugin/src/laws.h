// Python's min and max on two floats (the first argument unless the second is strictly
// beyond it), so the C laws take the same branches as the Python reference.
#ifndef HEMOB_LAWS_H
#define HEMOB_LAWS_H
static inline double hm_min(double a, double b) { return b < a ? b : a; }
static inline double hm_max(double a, double b) { return b > a ? b : a; }
static inline double hm_clip(double x, double lo, double hi) { return hm_min(hm_max(x, lo), hi); }
#endif
