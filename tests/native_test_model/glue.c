/* The glue of the test model's binary (build_fmus.build_native generates one per model). */
#include "fmi2_native.h"

extern const NativeModel Accumulator_MODEL;
const NativeModel *const NATIVE_MODEL = &Accumulator_MODEL;
const char NATIVE_GUID[] = "";
