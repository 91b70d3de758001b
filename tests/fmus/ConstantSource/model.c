/* ConstantSource: elapsed' = 1, y = level (no direct feedthrough: it has no input). */
#include "model_gen.h"

void model_derivatives(const double *v, double *dx)
{
    (void)v;
    dx[STATE_elapsed] = 1.0;
}

void model_outputs(double *v)
{
    v[VR_y] = v[VR_level];
}
