/*
 * VK_LAYER_ETTS_strip_ext: a Vulkan layer that removes, from vkCreateDevice, the device
 * extensions the driver does not offer, instead of letting device creation fail.
 *
 * SAPIEN 2.2.2 always requests VK_KHR_external_semaphore_fd (for CUDA interop it does not use
 * when rendering offscreen), and Mesa's lavapipe (the CPU Vulkan driver) does not offer it, so
 * vkCreateDevice returns VK_ERROR_EXTENSION_NOT_PRESENT. With this layer the request is dropped
 * (one line on stderr says which) and everything else passes through untouched.
 *
 * Build: cc -shared -fPIC -O2 -o libetts_vk_strip_ext.so vk_strip_ext.c   (needs libvulkan-dev)
 * `etts setup simpler` builds it and writes its layer manifest next to it.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <vulkan/vk_layer.h>
#include <vulkan/vulkan.h>

#define EXPORT __attribute__((visibility("default")))

/* One instance at a time is all SAPIEN makes; the next layer's entry points are kept here. */
static PFN_vkGetInstanceProcAddr next_instance_proc;
static PFN_vkGetDeviceProcAddr next_device_proc;
static VkInstance current_instance;

static VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL layer_GetInstanceProcAddr(VkInstance, const char *);
static VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL layer_GetDeviceProcAddr(VkDevice, const char *);

/* The loader's link info in a create-info chain (instance or device). */
static void *find_link(const void *next, VkStructureType type) {
  const VkLayerInstanceCreateInfo *info = next;
  while (info && !(info->sType == type && info->function == VK_LAYER_LINK_INFO))
    info = info->pNext;
  return (void *)info;
}

static VKAPI_ATTR VkResult VKAPI_CALL layer_CreateInstance(const VkInstanceCreateInfo *create_info,
                                                           const VkAllocationCallbacks *allocator,
                                                           VkInstance *instance) {
  VkLayerInstanceCreateInfo *link = find_link(create_info->pNext, VK_STRUCTURE_TYPE_LOADER_INSTANCE_CREATE_INFO);
  if (!link) return VK_ERROR_INITIALIZATION_FAILED;
  next_instance_proc = link->u.pLayerInfo->pfnNextGetInstanceProcAddr;
  link->u.pLayerInfo = link->u.pLayerInfo->pNext; /* advance the chain for the next layer */
  PFN_vkCreateInstance create = (PFN_vkCreateInstance)next_instance_proc(VK_NULL_HANDLE, "vkCreateInstance");
  if (!create) return VK_ERROR_INITIALIZATION_FAILED;
  VkResult result = create(create_info, allocator, instance);
  if (result == VK_SUCCESS) current_instance = *instance;
  return result;
}

static int offered(const VkExtensionProperties *props, uint32_t count, const char *name) {
  for (uint32_t i = 0; i < count; i++)
    if (strcmp(props[i].extensionName, name) == 0) return 1;
  return 0;
}

static VKAPI_ATTR VkResult VKAPI_CALL layer_CreateDevice(VkPhysicalDevice physical,
                                                         const VkDeviceCreateInfo *create_info,
                                                         const VkAllocationCallbacks *allocator,
                                                         VkDevice *device) {
  VkLayerDeviceCreateInfo *link = find_link(create_info->pNext, VK_STRUCTURE_TYPE_LOADER_DEVICE_CREATE_INFO);
  if (!link) return VK_ERROR_INITIALIZATION_FAILED;
  PFN_vkGetInstanceProcAddr instance_proc = link->u.pLayerInfo->pfnNextGetInstanceProcAddr;
  next_device_proc = link->u.pLayerInfo->pfnNextGetDeviceProcAddr;
  link->u.pLayerInfo = link->u.pLayerInfo->pNext;
  PFN_vkCreateDevice create = (PFN_vkCreateDevice)instance_proc(current_instance, "vkCreateDevice");
  PFN_vkEnumerateDeviceExtensionProperties enumerate =
      (PFN_vkEnumerateDeviceExtensionProperties)instance_proc(current_instance, "vkEnumerateDeviceExtensionProperties");
  if (!create || !enumerate) return VK_ERROR_INITIALIZATION_FAILED;

  uint32_t count = 0;
  if (enumerate(physical, NULL, &count, NULL) != VK_SUCCESS) return create(physical, create_info, allocator, device);
  VkExtensionProperties *props = calloc(count ? count : 1, sizeof *props);
  const char **keep = calloc(create_info->enabledExtensionCount + 1, sizeof *keep);
  if (!props || !keep) {
    free(props);
    free(keep);
    return VK_ERROR_OUT_OF_HOST_MEMORY;
  }
  enumerate(physical, NULL, &count, props);
  uint32_t kept = 0;
  for (uint32_t i = 0; i < create_info->enabledExtensionCount; i++) {
    const char *name = create_info->ppEnabledExtensionNames[i];
    if (offered(props, count, name))
      keep[kept++] = name;
    else
      fprintf(stderr, "[VK_LAYER_ETTS_strip_ext] the driver lacks %s; not requesting it\n", name);
  }
  VkDeviceCreateInfo stripped = *create_info;
  stripped.enabledExtensionCount = kept;
  stripped.ppEnabledExtensionNames = keep;
  VkResult result = create(physical, &stripped, allocator, device);
  free(props);
  free(keep);
  return result;
}

static VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL layer_GetInstanceProcAddr(VkInstance instance, const char *name) {
  if (strcmp(name, "vkGetInstanceProcAddr") == 0) return (PFN_vkVoidFunction)layer_GetInstanceProcAddr;
  if (strcmp(name, "vkGetDeviceProcAddr") == 0) return (PFN_vkVoidFunction)layer_GetDeviceProcAddr;
  if (strcmp(name, "vkCreateInstance") == 0) return (PFN_vkVoidFunction)layer_CreateInstance;
  if (strcmp(name, "vkCreateDevice") == 0) return (PFN_vkVoidFunction)layer_CreateDevice;
  return next_instance_proc ? next_instance_proc(instance, name) : NULL;
}

static VKAPI_ATTR PFN_vkVoidFunction VKAPI_CALL layer_GetDeviceProcAddr(VkDevice device, const char *name) {
  if (strcmp(name, "vkGetDeviceProcAddr") == 0) return (PFN_vkVoidFunction)layer_GetDeviceProcAddr;
  return next_device_proc ? next_device_proc(device, name) : NULL;
}

EXPORT VKAPI_ATTR VkResult VKAPI_CALL vkNegotiateLoaderLayerInterfaceVersion(VkNegotiateLayerInterface *iface) {
  if (iface->loaderLayerInterfaceVersion > 2) iface->loaderLayerInterfaceVersion = 2;
  iface->pfnGetInstanceProcAddr = layer_GetInstanceProcAddr;
  iface->pfnGetDeviceProcAddr = layer_GetDeviceProcAddr;
  iface->pfnGetPhysicalDeviceProcAddr = NULL;
  return VK_SUCCESS;
}
