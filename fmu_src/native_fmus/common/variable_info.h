/* The VariableInfo table entry of a native model (embedded in every generated <Model>_variables.h). */
#ifndef SERVO_COSIM_VARIABLE_INFO
#define SERVO_COSIM_VARIABLE_INFO
#include <stddef.h>
typedef enum { TYPE_REAL, TYPE_INTEGER } VariableType;
typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT } VariableCausality;
/* One FMI scalar variable: value reference = position in the model's table. */
typedef struct {
    const char *name;
    VariableType type;
    VariableCausality causality;
    size_t offset; /* of the value in the model's Variables struct */
} VariableInfo;
#endif
