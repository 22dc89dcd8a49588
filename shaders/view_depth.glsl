/* Distance of p along the view ray from the camera (u_eye: camera position, 1; or the direction towards
 * an orthographic camera, 0): the depth the coverage pass averages and the shading passes step along. */
float view_depth(vec3 p)
{
  return (u_eye.w > 0.5) ? length(u_eye.xyz - p) : -dot(u_eye.xyz, p);
}
