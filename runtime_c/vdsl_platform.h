/* One source for C99 and OpenCL C.
 *
 * Runtime code (grids, marcher) is written once against these macros: compiled as C99 they
 * expand to plain C, compiled by an OpenCL compiler (__OPENCL_VERSION__ is defined) they give
 * the address-space qualifiers OpenCL needs. Keep this header free of anything but macros and
 * fixed-width types, so the layout of every struct is identical on both sides.
 */
#ifndef VDSL_PLATFORM_H
#define VDSL_PLATFORM_H

#ifdef __OPENCL_VERSION__
  #define VDSL_OPENCL 1
  #define VDSL_GLOBAL __global
  #define VDSL_CONSTANT __constant
  #define VDSL_KERNEL __kernel
  #define VDSL_INLINE static inline
  typedef int int32_t;
  typedef uint uint32_t;
  typedef long int64_t;
  typedef ulong uint64_t;
#else
  #include <stdint.h>
  #include <math.h>
  #define VDSL_GLOBAL
  #define VDSL_CONSTANT const
  #define VDSL_KERNEL
  #define VDSL_INLINE static inline
#endif

#endif
