/* gpi_controller.c - the fixed FMI wrapper of an exported controller (gpi_controller.h).
 * No law here: law_sample() is generated into model.c. */
#include <string.h>

#include "gpi_controller.h"
#include "law_gen.h"
#include "model_gen.h"

/* the outputs at this communication point, from the inputs set there; memory unchanged */
void model_outputs(double *v)
{
    double next[LAW_MEMORY_SIZE], out[LAW_OUTPUTS];
    law_sample(v, next, out);
    law_write_outputs(v, out);
}

/* doStep: the sample at this communication point, taken */
void model_sample(double *v)
{
    double next[LAW_MEMORY_SIZE], out[LAW_OUTPUTS];
    law_sample(v, next, out);
    memcpy(&v[LAW_MEMORY_VR], next, sizeof next);
    law_write_outputs(v, out);
}
