// Build configuration of the OSQP library inside the `osqp` wheel (its headers include this file,
// which the wheel does not ship): double precision, int indices, builtin algebra, unpacked settings.
#pragma once
#define OSQP_ALGEBRA_BUILTIN
