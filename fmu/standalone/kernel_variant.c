/* The step kernel (vbi_core/_kernel.c) once more, for a faster instruction-set level:
 * compiled with -march=x86-64-v3 or -v4 and -DVBI_SUFFIX=_v3 / _v4, its entry points
 * renamed so that the standalone FMU's library holds the baseline and these variants
 * side by side and picks one by asking the CPU (engine.c, vbi_cpu_level). */
#ifndef VBI_SUFFIX
#error "compile with -DVBI_SUFFIX=_v3 (or _v4)"
#endif
#define VBI_CAT2(a, b) a##b
#define VBI_CAT(a, b) VBI_CAT2(a, b)
#define vbi_capture VBI_CAT(vbi_capture, VBI_SUFFIX)
#define vbi_kinematics VBI_CAT(vbi_kinematics, VBI_SUFFIX)
#define vbi_refresh VBI_CAT(vbi_refresh, VBI_SUFFIX)
#define vbi_solve VBI_CAT(vbi_solve, VBI_SUFFIX)
#define vbi_step VBI_CAT(vbi_step, VBI_SUFFIX)
#define vbi_peaks VBI_CAT(vbi_peaks, VBI_SUFFIX)
#define vbi_advance VBI_CAT(vbi_advance, VBI_SUFFIX)
#define vbi_advance_batch VBI_CAT(vbi_advance_batch, VBI_SUFFIX)
#define vbi_sincos VBI_CAT(vbi_sincos, VBI_SUFFIX)
#include "../../vbi_core/_kernel.c"
