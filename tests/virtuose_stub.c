/* A stand-in for Haption's VirtuoseAPI shared library, built by tests/test_haption.py.
 *
 * It exports the functions the sandbox binds, with the prototypes of VirtuoseAPI.h, and
 * records every call (its arguments as the C side received them) in a text log, so a test
 * sees exactly what crossed the ctypes boundary. stub_* functions let the test set the pose
 * and button the "device" reports, make calls fail, and read the log.
 */
#include <stdio.h>
#include <string.h>

typedef void *VirtContext;
typedef enum { COMMAND_TYPE_NONE = 0, COMMAND_TYPE_IMPEDANCE = 3 } VirtCommandType;
typedef enum { INDEXING_ALL = 0 } VirtIndexingType;

static int controller; /* its address is the context handed out */
static char log_text[1 << 20];
static size_t log_used;
static float pose[7] = {0, 0, 0, 0, 0, 0, 1};
static int buttons[8];
static int fail_open, fail_position, error_code;

static void record(const char *text) {
    size_t n = strlen(text);
    if (log_used + n + 1 < sizeof log_text) {
        memcpy(log_text + log_used, text, n);
        log_used += n;
        log_text[log_used++] = '\n';
        log_text[log_used] = 0;
    }
}

static const char *ctx(VirtContext VC) { return VC == &controller ? "VC" : "BAD_CONTEXT"; }

VirtContext virtOpen(const char *address) {
    char line[256];
    snprintf(line, sizeof line, "virtOpen(%s)", address);
    record(line);
    if (fail_open) {
        error_code = 2; /* VIRT_E_COMMUNICATION_FAILURE */
        return NULL;
    }
    return &controller;
}

int virtClose(VirtContext VC) {
    char line[64];
    snprintf(line, sizeof line, "virtClose(%s)", ctx(VC));
    record(line);
    return 0;
}

int virtGetErrorCode(VirtContext VC) { (void)VC; return error_code; }

char *virtGetErrorMessage(int code) {
    return code == 2 ? "Communication failure" : "Unknown error";
}

#define INT_SETTER(name)                                                         \
    int name(VirtContext VC, int value) {                                        \
        char line[96];                                                           \
        snprintf(line, sizeof line, #name "(%s, %d)", ctx(VC), value);           \
        record(line);                                                            \
        return 0;                                                                \
    }
#define FLOAT_SETTER(name)                                                       \
    int name(VirtContext VC, float value) {                                      \
        char line[96];                                                           \
        snprintf(line, sizeof line, #name "(%s, %g)", ctx(VC), value);           \
        record(line);                                                            \
        return 0;                                                                \
    }
#define FRAME_SETTER(name)                                                       \
    int name(VirtContext VC, float *f) {                                         \
        char line[160];                                                          \
        snprintf(line, sizeof line, #name "(%s, [%g %g %g %g %g %g %g])", ctx(VC), \
                 f[0], f[1], f[2], f[3], f[4], f[5], f[6]);                      \
        record(line);                                                            \
        return 0;                                                                \
    }

int virtSetIndexingMode(VirtContext VC, VirtIndexingType mode) {
    char line[96];
    snprintf(line, sizeof line, "virtSetIndexingMode(%s, %d)", ctx(VC), (int)mode);
    record(line);
    return 0;
}

int virtSetCommandType(VirtContext VC, VirtCommandType type) {
    char line[96];
    snprintf(line, sizeof line, "virtSetCommandType(%s, %d)", ctx(VC), (int)type);
    record(line);
    return 0;
}

INT_SETTER(virtSetPowerOn)
FLOAT_SETTER(virtSetForceFactor)
FLOAT_SETTER(virtSetSpeedFactor)
FLOAT_SETTER(virtSetTimeStep)
FRAME_SETTER(virtSetBaseFrame)
FRAME_SETTER(virtSetObservationFrame)

/* Called every I/O period: counted, not logged line by line. */
static int position_calls, button_calls;

int virtGetPosition(VirtContext VC, float *pos) {
    if (VC != &controller) return -1;
    position_calls++;
    if (fail_position) {
        error_code = 2;
        return -1;
    }
    memcpy(pos, pose, sizeof pose);
    return 0;
}

int virtGetButton(VirtContext VC, int button, int *state) {
    if (VC != &controller || button < 0 || button >= 8) return -1;
    button_calls++;
    *state = buttons[button];
    return 0;
}

int virtSetForce(VirtContext VC, float *force) {
    char line[160];
    snprintf(line, sizeof line, "virtSetForce(%s, [%.3f %.3f %.3f %.3f %.3f %.3f])", ctx(VC),
             force[0], force[1], force[2], force[3], force[4], force[5]);
    record(line);
    return 0;
}

/* --- the test's handles --------------------------------------------------------------- */

void stub_set_pose(float x, float y, float z) { pose[0] = x; pose[1] = y; pose[2] = z; }
void stub_set_button(int button, int state) { buttons[button] = state; }
void stub_fail(int open, int position) { fail_open = open; fail_position = position; }
int stub_position_calls(void) { return position_calls; }
int stub_button_calls(void) { return button_calls; }
const char *stub_log(void) { return log_text; }
void stub_clear_log(void) { log_used = 0; log_text[0] = 0; }
