// Eq. (1) replay: a demo point in its frame's local coordinates, decoded into a target frame whose
// axes carry the distance scale. The one definition both passes use, so the IK pass decodes its
// targets to exactly the values the retarget pass writes to hand.npy.
#ifndef MASSREACH_DECODE_GLSL
#define MASSREACH_DECODE_GLSL

vec3 decode(TargetFrameGpu f, vec3 l) {
  return f.origin.xyz + f.axis_x.xyz * l.x + f.axis_y.xyz * l.y + f.axis_z.xyz * l.z;
}

#endif
