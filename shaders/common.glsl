// Shared by castforge's compute kernels. Include it after `layout(local_size_x_id = 0) in;`:
// gl_WorkGroupSize used before that declaration is the default (1, 1, 1).

// Dispatches larger than maxComputeWorkGroupCount.x are spread over y by CommandRecorder; this is the
// flat workgroup index whatever the split.
uint flatWorkgroupIndex() {
  return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x;
}
uint globalIndex() {
  return flatWorkgroupIndex() * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
}
