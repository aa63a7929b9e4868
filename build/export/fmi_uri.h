/*
 * fmi_uri.h: the one conversion of an FMI resource-location URI to a file path, shared by the
 * loader (fmi2_loader.c) and the bridge (pyfmi2_bridge.c); each includes it once.
 */
#ifndef LINKDAMP_FMI_URI_H
#define LINKDAMP_FMI_URI_H

#include <stdlib.h>
#include <string.h>

/* file:///a/b%20c/resources -> /a/b c/resources (caller frees). */
static char *uri_to_path(const char *uri)
{
    const char *p = uri;
    char *out, *q;
    if (uri == NULL) return NULL;
    if (strncmp(p, "file://localhost/", 17) == 0) p += 16;
    else if (strncmp(p, "file:///", 8) == 0) p += 7;
    else if (strncmp(p, "file:/", 6) == 0) p += 5;
    out = (char *)malloc(strlen(p) + 1);
    if (out == NULL) return NULL;
    for (q = out; *p != '\0'; p++) {
        if (p[0] == '%' && p[1] != '\0' && p[2] != '\0') {
            char hex[3] = {p[1], p[2], '\0'};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end == '\0') {
                *q++ = (char)v;
                p += 2;
                continue;
            }
        }
        *q++ = *p;
    }
    *q = '\0';
    while (q > out + 1 && q[-1] == '/') *--q = '\0';
    return out;
}

#endif
