/* Deferred shading pass: one closed-form evaluation per hair pixel (the nearest strand); outputs R, TT,
 * TRT and multiple scattering premultiplied by 1 - exp(-tau), tau the summed optical depth of all
 * strands there.  SHADE_FLAGS (a compile-time constant, one shader variant per value) selects the
 * terms; with bit 64 the multiple scattering comes from the half-rate pass (ms_half_frag.glsl) through
 * a hair-aware bilinear upsampling.  A light chunk after the first (counts.y > 0) adds its colour
 * with alpha 0.  Meshes are holdouts: colour and alpha 0 where they hide the hair or stand alone. */

/* the half-rate MS at full-rate pixel p: bilinear over the four nearest blocks that hold hair (alpha 1) */
vec3 upsampled_ms(ivec2 p)
{
  vec2 s = (vec2(p) + 0.5) * 0.5 - 0.5;
  vec2 i0 = floor(s);
  vec2 f = s - i0;
  ivec2 last = textureSize(u_ms_half, 0) - 1;
  vec4 acc = vec4(0.0);
  for (int k = 0; k < 4; k++) {
    ivec2 o = ivec2(k & 1, k >> 1);
    float w = ((o.x == 1) ? f.x : 1.0 - f.x) * ((o.y == 1) ? f.y : 1.0 - f.y);
    vec4 m = texelFetch(u_ms_half, clamp(ivec2(i0) + o, ivec2(0), last), 0);
    acc += w * m.a * vec4(m.rgb, 1.0);
  }
  return acc.rgb / max(acc.a, 1.0e-6);
}

void main()
{
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec3 u, v, wo, pos;
  HairParams prm;
  if (!hair_pixel(p, u, v, wo, pos, prm)) {
    o_r = vec4(0.0);          /* no hair: transparent, and a mesh there is a holdout (colour and alpha 0) */
    o_tt = vec4(0.0);
    o_trt = vec4(0.0);
    o_ms = vec4(0.0);
    return;
  }
  vec3 r, tt, trt, ms;
  shade(prm, u, v, wo, pos, visible_hair(p, pos), SHADE_FLAGS, r, tt, trt, ms);
  if ((SHADE_FLAGS & FLAG_UPSAMPLE) != 0) {
    ms = upsampled_ms(p);
  }
  /* the hair's own coverage: a mesh behind it is a holdout and adds no alpha, as in Blender */
  float hair_alpha = 1.0 - exp(-texelFetch(gb_coverage, p, 0).x);
  float alpha = hair_alpha * ((hair.counts.y == 0) ? 1.0 : 0.0);
  o_r = vec4(r * hair_alpha, alpha);
  o_tt = vec4(tt * hair_alpha, alpha);
  o_trt = vec4(trt * hair_alpha, alpha);
  o_ms = vec4(ms * hair_alpha, alpha);
}
