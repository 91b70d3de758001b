/* gpi_controller.h - the fixed FMI side of a controller FMU of `gpi-cosim export`.
 *
 * Everything that computes is generated: model.c holds the controller's law, traced from
 * its Python description (gpi_cosim/control, printed by gpi_cosim/export/law_c.py) with
 * the same operations in the same order, and law_gen.h the sizes below. This wrapper only
 * connects the law to the FMI layer of fmus/common: model_outputs() gives the outputs at
 * the current communication point (the memory unchanged), model_sample() takes the
 * sample and commits the memory.
 */
#ifndef GPI_CONTROLLER_H
#define GPI_CONTROLLER_H

/* One sample at the communication point of the value array v: the memory after it into
 * `next` (LAW_MEMORY_SIZE doubles, the discrete locals from LAW_MEMORY_VR on), the
 * outputs into `out` (LAW_OUTPUTS doubles: u in the plant's unit, then the estimates). */
void law_sample(const double *v, double *next, double *out);

/* The outputs of law_sample into their value references. */
void law_write_outputs(double *v, const double *out);

#endif /* GPI_CONTROLLER_H */
