// Floats stored as 64-bit words: lavapipe (llvmpipe 22.3) runs every storage-buffer store as a
// loop over the subgroup's lanes with one scalar store per component inside, so a 64-bit
// component stores two floats and a u64vec2 four in one loop (the device needs shaderInt64; the
// including shader enables GL_EXT_shader_explicit_arithmetic_types_int64). Loads read as 64-bit
// words measured no faster.
#ifndef MASSREACH_WORDS_GLSL
#define MASSREACH_WORDS_GLSL

// Two floats as one 64-bit word, the low one first in memory: the same bytes as the two floats.
uint64_t pair(float low, float high) {
  return packUint2x32(uvec2(floatBitsToUint(low), floatBitsToUint(high)));
}

#endif
